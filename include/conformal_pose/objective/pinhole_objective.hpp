/// @file
/// The built-in objective in closed form: PinholeReprojectionTerm (objective/reprojection_term.hpp)
/// on a pinhole camera, every HessianKind, no autodiff, fixed-size accumulation, no allocation.
///
/// Per term (docs/design.md 2.7), with r = pi(R z + t) - x, J = dr/dy (2x6, rotation/tangent_chart.hpp),
/// W symmetric, s = r^T W r, w = W r, g = J^T w, rho' = rho'(s), rho'' = rho''(s):
///   dO_n/dy      = 2 rho' g
///   d2O_n/dy2    = 2 rho' (J^T W J + sum_k w_k d2r_k/dy2) + 4 rho'' g g^T
///   d2O_n/dy dx_n = -2 rho' J^T W - 4 rho'' g w^T       (dr/dx_n = -I, r affine in x: d2r/dydx = 0)
/// H_yx is therefore exact from first-order Jacobians. HessianKind::GaussNewton drops the
/// curvature term 2 rho' sum_k w_k d2r_k/dy2 from H_yy (and only there): cheaper, exact at zero
/// residual, about 1e-3 relative off at 1.5 px noise. RobustGaussNewton also clamps rho'' at 0
/// (PSD: the negative rho'' of Huber/Cauchy would make it indefinite; Triggs et al. 2000, "Bundle
/// adjustment, a modern synthesis", sec. 4.3). HessianKind::Exact matches the nested-autodiff
/// TermObjective of the same term to rounding (test_ift).
///
/// Speed: PinholeObjective keeps a copy of its terms in blocks of four (structure of arrays within a
/// block) and linearizes them in Eigen packets, four keypoints per packet, with the loss's branch-free
/// evaluate4; a PinholeTermsView over the caller's terms gathers the same fields and gives the same
/// numbers (test_ift). The whole loop is one flattened function (CONFORMAL_POSE_FLATTEN): with the
/// per-term kernel called out of line it ran at half the speed. A default GCC x86-64 build also
/// carries a copy of the blocked loop compiled for AVX2, which PinholeObjective::linearize runs on
/// CPUs that have it (core/kernel_isa.hpp: kernel_isa, limit_kernel_isa): the same double arithmetic,
/// so the same bits, at 1.4x the SSE2 rate at N = 1024 (bench_kernel). A CONFORMAL_POSE_FAST_MATH
/// build also carries one compiled for AVX2 and FMA, to rounding (core/kernel_isa.hpp).
///
/// Usage:
/// \code
///   PinholeObjective<HuberLoss> objective(camera, object_points, HuberLoss(1.345));
///   for (n ...) objective.observe(n, keypoint[n], Sigma[n].inverse());
///   Linearization lin;
///   objective.linearize(pose, HessianKind::Exact, lin);
/// \endcode
///
/// Read next: `conformal_pose/objective/linearization.hpp` (what linearize() fills, and the
/// single-precision flags), `conformal_pose/pnp/refine.hpp` (the refiner that steps on it).
#pragma once

#include <cmath>
#include <cstddef>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

#include <Eigen/Core>  // with EIGEN_VECTORIZE_AVX, also the AVX intrinsics (immintrin.h)

#include "conformal_pose/camera/pinhole.hpp"
#include "conformal_pose/core/common.hpp"
#include "conformal_pose/core/kernel_isa.hpp"
#include "conformal_pose/core/pose.hpp"
#include "conformal_pose/core/types.hpp"
#include "conformal_pose/objective/detail/pinhole_kernel.hpp"
#include "conformal_pose/objective/linearization.hpp"
#include "conformal_pose/objective/pose_objective.hpp"
#include "conformal_pose/objective/reprojection_term.hpp"

namespace conformal_pose {

/// Non-owning view of built-in pinhole terms and their keypoints (terms[n] pairs with keypoints[n]):
/// a PoseObjective over arrays the caller owns.
/// Each term keeps its own camera and loss (gathered lane by lane). Always double precision: the
/// allow_single_precision flags of the Linearization are ignored. The arrays must outlive the view
/// and hold at least n elements.
/// @tparam Loss the loss of the built-in term (objective/losses.hpp contract).
template <class Loss>
struct PinholeTermsView {
  const PinholeReprojectionTerm<Loss>* terms = nullptr;  ///< n terms, not owned
  const Eigen::Vector2d* keypoints = nullptr;  ///< n keypoints (px), not owned; keypoints[i] pairs with terms[i]
  std::size_t n = 0;  ///< number of correspondences N
  static constexpr bool has_gauss_newton = true;  ///< every HessianKind is made as requested

  /// @return number of correspondences N.
  std::size_t size() const { return n; }
  /// Linearizes sum_n term_n at the chart origin around `pose`, in closed form.
  /// @param pose the linearization point (object-to-camera).
  /// @param kind the H_yy model to make (stored in out.kind).
  /// @param out filled in place; H_yx too when out.with_H_yx.
  /// @return out.ok(). False with out.status = PointBehindCamera (out.bad_index: the lowest index
  ///         with depth Z <= 0 or NaN, out.bad_depth: that Z) or NonFinite; also false, out not
  ///         prepared, for an out-of-range `kind`.
  bool linearize(const Pose<double>& pose, HessianKind kind, Linearization& out) const {
    switch (kind) {
      case HessianKind::Exact: return detail::linearize_pinhole_terms<HessianKind::Exact>(terms, keypoints, n, pose, out);
      case HessianKind::GaussNewton:
        return detail::linearize_pinhole_terms<HessianKind::GaussNewton>(terms, keypoints, n, pose, out);
      case HessianKind::RobustGaussNewton:
        return detail::linearize_pinhole_terms<HessianKind::RobustGaussNewton>(terms, keypoints, n, pose, out);
    }
    return false;
  }
};

/// The built-in objective, owning its terms and keypoints: O = sum_n rho(r_n^T W_n r_n) on a pinhole
/// camera. Construct once per object; observe() the keypoints and weights of each image.
template <class Loss = HuberLoss>
/// @tparam Loss the loss shared by all terms (objective/losses.hpp contract); one with
///         evaluate4 runs branch-free.
class PinholeObjective {
 public:
  using Term = PinholeReprojectionTerm<Loss>;  ///< the per-correspondence term it evaluates in closed form
  static constexpr bool has_gauss_newton = true;  ///< every HessianKind is made as requested

  /// One term per object point, all on `camera` with `loss`; keypoints start at (0, 0) and weights
  /// at the identity until observe() sets them.
  /// @param camera pinhole intrinsics (px), shared by all terms.
  /// @param object_points object points z_n in the object frame (m), N entries (N = 0 allowed).
  /// @param loss the robust loss, shared by all terms (default-constructed parameters by default).
  /// @throws conformal_pose::invalid_argument if an object point is not finite.
  PinholeObjective(const PinholeCamera<double>& camera, const std::vector<Eigen::Vector3d>& object_points,
                   const Loss& loss = Loss{})
      : camera_(camera), loss_(loss), terms_(object_points.size()), keypoints_(object_points.size(), Eigen::Vector2d::Zero()) {
    blocks_.resize(object_points.size());
    for (std::size_t n = 0; n < object_points.size(); ++n) {
      if (!all_finite(object_points[n])) detail::throw_invalid("object point " + detail::to_string(n) + " is not finite");
      terms_[n].z = object_points[n];
      terms_[n].camera = camera;
      terms_[n].loss = loss;
      blocks_.set_point(n, object_points[n]);
      blocks_.set_observation(n, keypoints_[n], terms_[n].W);
    }
  }

  /// @return number of correspondences N.
  std::size_t size() const { return terms_.size(); }
  /// Keypoint n (pixels) and its weight W = Sigma_n^-1 (symmetric positive definite, 1/px^2).
  /// @param n correspondence index; std::out_of_range if n >= size() (nothing is changed then).
  /// @param x observed keypoint (px).
  /// @param W weight Sigma_n^-1 (1/px^2); symmetry and definiteness are not checked (the kernel
  ///        uses (W01 + W10) / 2).
  void observe(std::size_t n, const Eigen::Vector2d& x, const Eigen::Matrix2d& W) {
    keypoints_.at(n) = x;
    terms_[n].W = W;
    blocks_.set_observation(n, x, W);
  }
  /// The same numbers as view().linearize (to the bit), from the blocked copy of the terms: one
  /// camera and one loss for all, fields loaded four at a time, the loss's evaluate4 when it has one.
  /// With out.allow_single_precision and at least kSinglePrecisionMinTerms terms, the derivatives
  /// in single precision instead, without H_yx (out.single_precision says which was made, and
  /// with_H_yx is cleared; see Linearization); with only out.allow_single_precision_hessian, the
  /// same but with the gradient in double (out.single_precision_hessian).
  /// @param pose the linearization point (object-to-camera).
  /// @param kind the H_yy model to make (stored in out.kind).
  /// @param out filled in place; H_yx too when out.with_H_yx (and double precision is used).
  /// @return out.ok(). False with out.status = PointBehindCamera (out.bad_index: the lowest index
  ///         with depth Z <= 0 or NaN, out.bad_depth: that Z) or NonFinite; also false, out not
  ///         prepared, for an out-of-range `kind`.
  bool linearize(const Pose<double>& pose, HessianKind kind, Linearization& out) const {
    using P = detail::KernelPrecision;
    if ((out.allow_single_precision || out.allow_single_precision_hessian) && size() >= kSinglePrecisionMinTerms) {
      out.with_H_yx = false;  // a single-precision linearization holds none
      return out.allow_single_precision ? run<P::Single>(pose, kind, out) : run<P::SingleHessian>(pose, kind, out);
    }
    return run<P::Double>(pose, kind, out);
  }
  /// Fewest terms for which a single-precision linearization is made when allowed: below, the
  /// double one costs little more and keeps every refinement step in double. Above, it pays in
  /// every build: with SSE2 four floats take one register where four doubles take two, with AVX
  /// eight floats one where eight doubles take two (README, "Dense correspondences").
  static constexpr std::size_t kSinglePrecisionMinTerms = 32;

  /// @return a non-owning view of the terms and keypoints (always double precision), valid while
  ///         this object lives.
  PinholeTermsView<Loss> view() const { return {terms_.data(), keypoints_.data(), terms_.size()}; }
  /// @return the camera shared by all terms.
  const PinholeCamera<double>& camera() const { return camera_; }
  /// @return the terms (object point, current weight, camera, loss), in correspondence order.
  const std::vector<Term>& terms() const { return terms_; }
  /// @return the current keypoints (px), in correspondence order.
  const std::vector<Eigen::Vector2d>& keypoints() const { return keypoints_; }

 private:
  template <detail::KernelPrecision kPrecision>
  bool run(const Pose<double>& pose, HessianKind kind, Linearization& out) const {
    const KernelIsa isa = kernel_isa();
    (void)isa;  // unused in a build without the copies
#if CONFORMAL_POSE_DISPATCH_AVX2_FMA
    if (isa == KernelIsa::Avx2Fma) return run_in<KernelIsa::Avx2Fma, kPrecision>(pose, kind, out);
#endif
#if CONFORMAL_POSE_DISPATCH_AVX2
    if (isa == KernelIsa::Avx2) return run_in<KernelIsa::Avx2, kPrecision>(pose, kind, out);
#endif
    return run_in<KernelIsa::Baseline, kPrecision>(pose, kind, out);
  }
  template <KernelIsa kIsa, detail::KernelPrecision kPrecision>
  bool run_in(const Pose<double>& pose, HessianKind kind, Linearization& out) const {
    using Copy = detail::KernelCopy<kIsa>;
    switch (kind) {
      case HessianKind::Exact:
        return Copy::template run<HessianKind::Exact, kPrecision>(blocks_, camera_, loss_, pose, out);
      case HessianKind::GaussNewton:
        return Copy::template run<HessianKind::GaussNewton, kPrecision>(blocks_, camera_, loss_, pose, out);
      case HessianKind::RobustGaussNewton:
        return Copy::template run<HessianKind::RobustGaussNewton, kPrecision>(blocks_, camera_, loss_, pose, out);
    }
    return false;
  }

  PinholeCamera<double> camera_;
  Loss loss_;
  std::vector<Term> terms_;  ///< what view() and terms() show
  std::vector<Eigen::Vector2d> keypoints_;
  detail::PinholeTermBlocks blocks_;  ///< the same terms, blocked for linearize()
};

}  // namespace conformal_pose
