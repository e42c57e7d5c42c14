/// @file
/// Rotation and translation confidence ellipsoids from the propagated pose covariance, under three
/// region rules (design.md 2.8):
///  - Unit (the paper, eq. 14-15): {d : d^T Sigma_b^-1 d <= 1}. A first-order error ellipsoid,
///    NOT a coverage statement: the paper's 90% target gave 77-83% pose coverage.
///  - Linearized: the image of the keypoint regions under the linear map J is the Minkowski sum of
///    the flat ellipsoids Q_n = J_bn S_n J_bn^T; we return the outer ellipsoid
///    Q = (sum p_n)(sum Q_n / p_n), p_n > 0 (Kurzhanski & Valyi 1997, sec. 2.7), which contains
///    that sum for every choice of p. If all keypoints lie in their regions, the LINEARISED pose lies
///    in it; min-trace p_n = sqrt(tr Q_n), optionally refined towards min-volume.
///  - PoseConformal: Sigma_b scaled by c_b, the exact conformal quantile of s_i = d_i^T Sigma_b,i^-1 d_i
///    over a calibration set with true pose errors d_i: coverage >= 1 - eps per block, finite-sample,
///    whatever the nonlinearity (see calibrate_pose_scales).
#pragma once

#include <cmath>
#include <limits>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/LU>

#include "conformal_pose/calibration/conformal_quantile.hpp"
#include "conformal_pose/core/pose.hpp"
#include "conformal_pose/propagation/ellipsoid.hpp"
#include "conformal_pose/propagation/pose_covariance.hpp"
#include "conformal_pose/rotation/parameterization.hpp"

namespace conformal_pose {

enum class RegionRule { Unit, Linearized, PoseConformal };
inline const char* to_string(RegionRule r) {
  switch (r) {
    case RegionRule::Unit: return "unit";
    case RegionRule::Linearized: return "linearized";
    case RegionRule::PoseConformal: return "pose-conformal";
  }
  return "unknown";
}

enum class PoseRegionStatus {
  Success,
  Unbounded,   ///< a keypoint region or pose scale is infinite, or the volume overflows: all of R^3
  Singular,    ///< the rotation chart is singular at the estimate (Euler pitch = +-90)
  Degenerate,  ///< a propagated block is not positive definite (J rank-deficient)
};
inline const char* to_string(PoseRegionStatus s) {
  switch (s) {
    case PoseRegionStatus::Success: return "success";
    case PoseRegionStatus::Unbounded: return "unbounded";
    case PoseRegionStatus::Singular: return "singular rotation chart";
    case PoseRegionStatus::Degenerate: return "degenerate covariance";
  }
  return "unknown";
}

/// Per-block scales c_R, c_t for the PoseConformal rule (from calibrate_pose_scales).
struct PoseScales {
  double rotation = 1.0;
  double translation = 1.0;
};

struct PoseRegionOptions {
  RegionRule rule = RegionRule::Unit;
  PoseScales scales{};               ///< used by PoseConformal only
  bool linearized_min_volume = true;  ///< refine p_n towards the min-volume outer ellipsoid
  /// A rotation region that may come closer than this to the chart's singularity (its centre's
  /// margin minus its largest semi-axis, in degrees) is flagged near_singularity; unbounded ones too.
  double singularity_warning_deg = 5.0;
  /// Closer than this (degrees) the chart counts as singular: status Singular, no region. Floating
  /// point never lands exactly on pitch = 90, so "at" the singularity needs a tolerance.
  double singular_below_deg = 1e-6;
};

template <class Param>
struct PoseRegion {
  CONFORMAL_POSE_CHECK_ROTATION_PARAMETERIZATION(Param);
  PoseRegionStatus status = PoseRegionStatus::Success;
  std::string message;
  RegionRule rule = RegionRule::Unit;
  Pose<double> pose;           ///< the estimate: the regions' centre
  Ellipsoid3 rotation;         ///< in Param coordinates, degrees; center = Param::center(R_hat)
  Ellipsoid3 translation;      ///< metres; center = t_hat
  Matrix6d covariance = Matrix6d::Zero();  ///< Sigma_y in (Param deg, m)
  double singularity_margin_deg = std::numeric_limits<double>::infinity();
  bool near_singularity = false;

  bool ok() const { return status == PoseRegionStatus::Success || status == PoseRegionStatus::Unbounded; }

  /// Rotation coordinates of R relative to the estimate (what the ellipsoid is about).
  Eigen::Vector3d rotation_offset(const Eigen::Matrix3d& R) const { return Param::error(R, pose.R); }
  bool contains_rotation(const Eigen::Matrix3d& R) const { return ok() && rotation.contains_offset(rotation_offset(R)); }
  bool contains_translation(const Eigen::Vector3d& t) const { return ok() && translation.contains_offset(t - pose.t); }
  bool contains(const Pose<double>& p) const { return contains_rotation(p.R) && contains_translation(p.t); }
  /// sqrt of the Mahalanobis distance of a pose in each block's *shape* (scale ignored).
  double rotation_radius(const Eigen::Matrix3d& R) const { return std::sqrt(rotation.mahalanobis_squared(rotation_offset(R))); }
  double translation_radius(const Eigen::Vector3d& t) const { return std::sqrt(translation.mahalanobis_squared(t - pose.t)); }
};

namespace detail {

/// Outer ellipsoid of the Minkowski sum of flat ellipsoids {Q_n} (3x3 PSD).
inline Eigen::Matrix3d minkowski_outer(const std::vector<Eigen::Matrix3d>& Q, bool min_volume) {
  const std::size_t N = Q.size();
  std::vector<double> p(N, 0.0);
  auto assemble = [&](const std::vector<double>& w) {
    double sum_p = 0.0;
    Eigen::Matrix3d S = Eigen::Matrix3d::Zero();
    for (std::size_t n = 0; n < N; ++n)
      if (w[n] > 0.0) {
        sum_p += w[n];
        S += Q[n] / w[n];
      }
    return Eigen::Matrix3d(sum_p * S);
  };
  for (std::size_t n = 0; n < N; ++n) p[n] = std::sqrt(std::max(0.0, Q[n].trace()));
  Eigen::Matrix3d best = assemble(p);
  if (!min_volume) return best;
  // Fixed point of the volume's stationarity condition p_n = sqrt(tr(Q^-1 Q_n)); every iterate is a
  // valid outer ellipsoid, so keep the one of least determinant.
  double best_det = best.determinant();
  for (int it = 0; it < 20 && best_det > 0.0; ++it) {
    const Eigen::Matrix3d Qi = best.inverse();
    for (std::size_t n = 0; n < N; ++n) p[n] = std::sqrt(std::max(0.0, (Qi * Q[n]).trace()));
    const Eigen::Matrix3d cand = assemble(p);
    const double det = cand.determinant();
    if (!(det > 0.0) || !(det < best_det * (1.0 - 1e-12))) break;
    best = cand;
    best_det = det;
  }
  return best;
}

}  // namespace detail

/// The pose region from the IFT Jacobian in the local chart (rows delta [rad], t [m]).
template <class Param>
PoseRegion<Param> make_pose_region(const Pose<double>& pose_hat, const Matrix6Xd& J_local,
                                   const KeypointRegions<double>& regions, const PoseRegionOptions& options = {}) {
  PoseRegion<Param> out;
  out.rule = options.rule;
  out.pose = pose_hat;
  out.rotation.center = Param::center(pose_hat.R);
  out.translation.center = pose_hat.t;
  out.singularity_margin_deg = Param::singularity_margin_deg(pose_hat.R);
  out.near_singularity = out.singularity_margin_deg < options.singularity_warning_deg;
  if (J_local.cols() != 2 * static_cast<Eigen::Index>(regions.size()))
    detail::throw_invalid("Jacobian columns do not match 2 x keypoint regions", J_local.cols());
  if (!detail::all_finite(J_local)) detail::throw_invalid("IFT Jacobian is not finite");

  bool unbounded = false;
  for (const auto& k : regions) unbounded = unbounded || !k.bounded();
  if (unbounded) {
    out.status = PoseRegionStatus::Unbounded;
    out.message = "a keypoint region is the whole plane (infinite conformal quantile): the pose region is unbounded";
    out.rotation.scale = out.translation.scale = std::numeric_limits<double>::infinity();
    if (std::isfinite(out.singularity_margin_deg)) out.near_singularity = true;  // all of R^3 reaches it
    return out;
  }
  const Matrix6d A = J_param_local<Param>(pose_hat.R);
  if (!(out.singularity_margin_deg > options.singular_below_deg) || !detail::all_finite(A)) {
    out.status = PoseRegionStatus::Singular;
    out.message = std::string(Param::name) + " chart is singular at the estimate (margin " +
                  detail::to_string(out.singularity_margin_deg) + " deg); use the tangent parameterization";
    // No region was formed: unbounded ellipsoids (volume +inf), never the default unit ball.
    out.rotation.scale = out.translation.scale = std::numeric_limits<double>::infinity();
    return out;
  }
  // Sigma = (A J) Sigma_x (A J)^T = A (J Sigma_x J^T) A^T: the same matrix without a 6 x 2N temporary
  // (no heap allocation on the default path; tests/test_no_allocation.cpp).
  out.covariance = A * propagate_covariance(J_local, regions) * A.transpose();
  out.covariance = (0.5 * (out.covariance + out.covariance.transpose())).eval();
  out.rotation.shape = out.covariance.template topLeftCorner<3, 3>();
  out.translation.shape = out.covariance.template bottomRightCorner<3, 3>();

  if (options.rule == RegionRule::Linearized) {
    std::vector<Eigen::Matrix3d> QR(regions.size()), Qt(regions.size());
    for (std::size_t n = 0; n < regions.size(); ++n) {
      const Eigen::Matrix<double, 6, 2> Jn = A * J_local.middleCols<2>(2 * static_cast<Eigen::Index>(n));
      QR[n] = Jn.topRows<3>() * regions[n].shape() * Jn.topRows<3>().transpose();
      Qt[n] = Jn.bottomRows<3>() * regions[n].shape() * Jn.bottomRows<3>().transpose();
    }
    out.rotation.shape = detail::minkowski_outer(QR, options.linearized_min_volume);
    out.translation.shape = detail::minkowski_outer(Qt, options.linearized_min_volume);
  } else if (options.rule == RegionRule::PoseConformal) {
    if (!(options.scales.rotation > 0.0) || !(options.scales.translation > 0.0) || std::isnan(options.scales.rotation) ||
        std::isnan(options.scales.translation))
      detail::throw_invalid("pose-conformal scales must be positive", options.scales.rotation);
    out.rotation.scale = options.scales.rotation;
    out.translation.scale = options.scales.translation;
    if (!out.rotation.bounded() || !out.translation.bounded()) {
      out.status = PoseRegionStatus::Unbounded;
      out.message = "pose-conformal scale is infinite (calibration set too small for epsilon)";
      if (std::isfinite(out.singularity_margin_deg)) out.near_singularity = true;
      return out;
    }
  }
  if (!detail::is_spd3(out.rotation.shape) || !detail::is_spd3(out.translation.shape)) {
    out.status = PoseRegionStatus::Degenerate;
    out.message = "propagated covariance block is not positive definite (rank-deficient Jacobian)";
  } else if (!std::isfinite(out.rotation.volume()) || !std::isfinite(out.translation.volume())) {
    // Finite shape and scale whose volume exceeds the double range (a scale of 1e300, keypoint
    // regions of 1e150 px): no usable bound, reported as unbounded rather than as +inf volume.
    out.status = PoseRegionStatus::Unbounded;
    out.message = "region volume overflows the double range (rotation " + detail::to_string(out.rotation.volume()) +
                  ", translation " + detail::to_string(out.translation.volume()) +
                  "): reported as all of R^3";
    out.rotation.scale = out.translation.scale = std::numeric_limits<double>::infinity();
    if (std::isfinite(out.singularity_margin_deg)) out.near_singularity = true;
    return out;
  }
  // The warning is about the REGION, not only its centre: the singular set lies at chart distance
  // singularity_margin_deg from the centre, and no point of the ellipsoid is farther from the centre
  // than its largest semi-axis sqrt(c lambda_max), so a region that may come within the warning
  // distance is flagged (a wide region at pitch 70 can cross pitch 90, where Euler angles fold).
  if (std::isfinite(out.singularity_margin_deg) && detail::all_finite(out.rotation.shape)) {
    const double reach = out.rotation.semi_axes()(2);
    if (!(out.singularity_margin_deg - reach >= options.singularity_warning_deg)) out.near_singularity = true;
  }
  return out;
}

/// One calibration instance for the PoseConformal rule: the Unit-rule shapes and the true errors.
struct PoseCalibrationRecord {
  bool valid = false;  ///< false if the pipeline failed on this instance: it scores +inf (conservative)
  Eigen::Matrix3d shape_rotation = Eigen::Matrix3d::Identity();
  Eigen::Matrix3d shape_translation = Eigen::Matrix3d::Identity();
  Eigen::Vector3d error_rotation = Eigen::Vector3d::Zero();     ///< Param::error(R_gt, R_hat), degrees
  Eigen::Vector3d error_translation = Eigen::Vector3d::Zero();  ///< t_gt - t_hat, metres
};

/// The record of one calibration instance; uses the propagated covariance (the Unit shapes) whatever
/// rule `region` was built with.
template <class Param>
PoseCalibrationRecord make_pose_calibration_record(const PoseRegion<Param>& region, const Pose<double>& pose_gt) {
  PoseCalibrationRecord r;
  r.valid = region.status == PoseRegionStatus::Success;
  if (!r.valid) return r;
  r.shape_rotation = region.covariance.template topLeftCorner<3, 3>();
  r.shape_translation = region.covariance.template bottomRightCorner<3, 3>();
  r.error_rotation = region.rotation_offset(pose_gt.R);
  r.error_translation = pose_gt.t - region.pose.t;
  return r;
}

struct PoseScaleCalibration {
  double epsilon = 0.1;
  std::size_t n = 0;
  ConformalQuantile<double> rotation, translation;
  PoseScales scales;  ///< +inf where not finite
  bool finite = false;
  std::size_t invalid = 0;  ///< calibration instances on which the pipeline failed (scored +inf)
};

/// c_b = exact conformal quantile of s_i = d_i^T Shape_i^-1 d_i, per block. Since the keypoint
/// quantile q scales every Shape_i by the same factor, c_b Shape is independent of q: one split
/// serves both calibrations without breaking exchangeability.
inline PoseScaleCalibration calibrate_pose_scales(const std::vector<PoseCalibrationRecord>& records, double epsilon,
                                                  QuantileRule rule = QuantileRule::Exact) {
  detail::check_epsilon(epsilon);
  if (records.empty()) detail::throw_invalid("pose calibration set is empty (n = 0)");
  std::vector<double> sR, st;
  sR.reserve(records.size());
  st.reserve(records.size());
  PoseScaleCalibration c;
  const double inf = std::numeric_limits<double>::infinity();
  for (const auto& r : records) {
    if (!r.valid) {
      ++c.invalid;
      sR.push_back(inf);
      st.push_back(inf);
      continue;
    }
    const Eigen::LDLT<Eigen::Matrix3d> lR(r.shape_rotation), lt(r.shape_translation);
    const double a = r.error_rotation.dot(lR.solve(r.error_rotation));
    const double b = r.error_translation.dot(lt.solve(r.error_translation));
    sR.push_back(std::isfinite(a) ? a : inf);
    st.push_back(std::isfinite(b) ? b : inf);
  }
  c.epsilon = epsilon;
  c.n = records.size();
  c.rotation = conformal_quantile(sR, epsilon, rule);
  c.translation = conformal_quantile(st, epsilon, rule);
  c.scales.rotation = c.rotation.quantile;
  c.scales.translation = c.translation.quantile;
  c.finite = c.rotation.finite && c.translation.finite;
  return c;
}

}  // namespace conformal_pose
