/// @file
/// Closed-form IFT Jacobian for the built-in ReprojectionTerm<PinholeCamera<double>, Loss>: no
/// autodiff, fixed-size 6x6 accumulation, no allocation when the caller's result is reused.
///
/// Per term (design.md 2.7), with r = pi(R z + t) - x, J = dr/dy (2x6, ift/local_chart.hpp),
/// W symmetric, s = r^T W r, w = W r, g = J^T w, rho' = rho'(s), rho'' = rho''(s):
///   dO_n/dy      = 2 rho' g
///   d2O_n/dy2    = 2 rho' (J^T W J + sum_k w_k d2r_k/dy2) + 4 rho'' g g^T
///   d2O_n/dy dx_n = -2 rho' J^T W - 4 rho'' g w^T       (dr/dx_n = -I, r affine in x: d2r/dydx = 0)
/// H_yx is therefore exact from first-order Jacobians. HessianMode::GaussNewton drops the
/// curvature term 2 rho' sum_k w_k d2r_k/dy2 from H_yy (and only there): cheaper, exact at zero
/// residual, about 1e-3 relative off at 1.5 px noise. HessianMode::Exact keeps it and matches the
/// generic autodiff path of ift/ift.hpp to rounding.
#pragma once

#include <cstddef>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "conformal_pose/camera/pinhole.hpp"
#include "conformal_pose/ift/ift.hpp"
#include "conformal_pose/ift/local_chart.hpp"
#include "conformal_pose/pnp/objective.hpp"

namespace conformal_pose {

enum class HessianMode {
  Exact,        ///< full d2O/dy2, including sum_k (W r)_k d2 r_k / dy2
  GaussNewton,  ///< drops that residual-curvature term (see the file header)
};

template <class Loss>
using PinholeReprojectionTerm = ReprojectionTerm<PinholeCamera<double>, Loss>;

namespace detail {

/// Per-term pieces shared by the IFT and the refiner.
template <class Loss>
struct ReprojectionTermDerivatives {
  PinholePoint pt;
  Eigen::Matrix2d W;  ///< symmetric part of the term's weight
  Eigen::Vector2d w;  ///< W r
  double s = 0.0, rho = 0.0, rho1 = 0.0, rho2 = 0.0;

  /// Returns false if the point is not in front of the camera.
  bool compute(const PinholeReprojectionTerm<Loss>& term, const Eigen::Matrix3d& R, const Eigen::Vector3d& t,
               const Eigen::Vector2d& x) {
    if (!project_pinhole(term.camera, R, t, term.z, x, pt)) return false;
    W(0, 0) = term.W(0, 0);
    W(1, 1) = term.W(1, 1);
    W(0, 1) = W(1, 0) = 0.5 * (term.W(0, 1) + term.W(1, 0));
    w.noalias() = W * pt.r;
    s = pt.r.dot(w);
    rho = term.loss(s);
    rho1 = term.loss.d1(s);
    rho2 = term.loss.d2(s);
    return true;
  }
  /// p-space gradient of the term: 2 rho' J_pi^T W r.
  Eigen::Vector3d gradient_p() const { return (2.0 * rho1) * (pt.J_pi_p.transpose() * w); }
  /// d2 rho / dr2 = 2 rho' W + c w w^T (c = 4 rho'' for the exact Hessian).
  Eigen::Matrix2d middle(double c) const {
    Eigen::Matrix2d M2 = (2.0 * rho1) * W;
    if (c != 0.0) M2.noalias() += c * (w * w.transpose());
    return M2;
  }
};

}  // namespace detail

/// Fast IFT into a caller-provided result (J storage reused when the size matches).
/// Refusals as in ift/ift.hpp, plus PointBehindCamera.
template <class Loss>
void ift_jacobian_fast(const PinholeReprojectionTerm<Loss>* terms, const Eigen::Vector2d* keypoints, std::size_t n,
                       const Pose<double>& pose_hat, IftResult& out, const IftOptions& options = {},
                       HessianMode mode = HessianMode::Exact) {
  detail::ift_prepare(out, n);
  if (!detail::pose_and_keypoints_finite(pose_hat, keypoints, n)) {
    detail::ift_refuse_non_finite_input(out);
    return;
  }
  Vector6d gradient = Vector6d::Zero();
  double scale = 0.0;
  detail::ChartHessianAccumulator acc;
  detail::ReprojectionTermDerivatives<Loss> td;
  for (std::size_t i = 0; i < n; ++i) {
    if (!td.compute(terms[i], pose_hat.R, pose_hat.t, keypoints[i])) {
      out.status = IftStatus::PointBehindCamera;
      out.message = "point " + detail::to_string(i) + " has depth " + detail::to_string(td.pt.p(2)) +
                    " <= 0 under the pose";
      out.gradient_norm = std::numeric_limits<double>::infinity();
      out.condition_number = std::numeric_limits<double>::infinity();
      out.J_pose_keypoints.setConstant(std::numeric_limits<double>::quiet_NaN());
      return;
    }
    const Eigen::Vector3d& q = td.pt.q;
    const Eigen::Vector3d a = td.gradient_p();
    const Vector6d gi = detail::chart_pullback(q, a);
    gradient += gi;
    // C = J_pi^T (d2 rho / dr2): p-space mixed block, since dr/dx = -I.
    const Eigen::Matrix<double, 3, 2> C = td.pt.J_pi_p.transpose() * td.middle(4.0 * td.rho2);
    Eigen::Matrix3d Q = C * td.pt.J_pi_p;
    if (mode == HessianMode::Exact) {
      Q.noalias() += (2.0 * td.rho1) * detail::pinhole_projection_curvature(terms[i].camera, td.pt.p, td.w);
      acc.add_rotation_curvature(q, a);
    }
    acc.add(q, Q);
    auto block = out.J_pose_keypoints.template middleCols<2>(static_cast<Eigen::Index>(2 * i));
    block.col(0) = -detail::chart_pullback(q, C.col(0));
    block.col(1) = -detail::chart_pullback(q, C.col(1));
    scale += gi.cwiseAbs().sum() + block.cwiseAbs().sum();
  }
  acc.store(out.H_yy);
  detail::ift_finish(out, gradient, scale, options);
}

template <class Loss>
void ift_jacobian_fast(const std::vector<PinholeReprojectionTerm<Loss>>& terms, const Pose<double>& pose_hat,
                       const std::vector<Eigen::Vector2d>& keypoints, IftResult& out, const IftOptions& options = {},
                       HessianMode mode = HessianMode::Exact) {
  if (terms.size() != keypoints.size())
    detail::throw_invalid("ift_jacobian_fast: terms and keypoints differ in size; keypoints.size()", keypoints.size());
  ift_jacobian_fast(terms.data(), keypoints.data(), terms.size(), pose_hat, out, options, mode);
}

template <class Loss>
IftResult ift_jacobian_fast(const std::vector<PinholeReprojectionTerm<Loss>>& terms, const Pose<double>& pose_hat,
                            const std::vector<Eigen::Vector2d>& keypoints, const IftOptions& options = {},
                            HessianMode mode = HessianMode::Exact) {
  IftResult out;
  ift_jacobian_fast(terms, pose_hat, keypoints, out, options, mode);
  return out;
}

}  // namespace conformal_pose
