/// @file
/// Rotation and translation confidence ellipsoids from the propagated pose covariance, under five
/// region rules (docs/design.md 2.8):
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
///  - Joint (docs/design.md 9): the 6-D ellipsoid {d : d^T (D Sigma D)^-1 d <= c} of the full Sigma (the
///    rotation-translation correlation kept), D = diag(sqrt(w_R) I3, sqrt(w_t) I3), with c and w_b from
///    calibrate_joint_scale: P(whole pose in it) >= 1 - eps, finite-sample. `joint` holds it;
///    `rotation` / `translation` hold its shadows (block shape Sigma_bb at scale c w_b), so every
///    consumer of the two blocks keeps working; contains() tests the 6-D ellipsoid.
///  - JointProduct: the product of the two block ellipsoids at the scales c m_R, c m_t of
///    calibrate_joint_product_scales: P(both blocks) >= 1 - eps; smaller blocks than the shadows.
/// Chart: the joint rules are computed in chart Param throughout (shape A Sigma A^T, error
/// Param::error), which is consistent as long as the scales were calibrated in the same chart (the
/// guarantee needs only exchangeability, not a particular chart); the CLI refuses a calibration file
/// of another chart. Tangent is recommended (no singularity, no wrap of the Euler error).
///
/// Read next: `calibration/pose_scale_calibration.hpp` (how the PoseConformal / Joint scales are
/// calibrated from make_pose_calibration_record), `pipeline/pose_estimator.hpp` (the pipeline that
/// calls make_pose_region after refinement and the IFT).
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <limits>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/LU>

#include "conformal_pose/calibration/pose_scale_calibration.hpp"
#include "conformal_pose/core/names.hpp"
#include "conformal_pose/core/pose.hpp"
#include "conformal_pose/core/symmetric_eigen.hpp"
#include "conformal_pose/core/types.hpp"
#include "conformal_pose/ift/ift.hpp"
#include "conformal_pose/keypoints/keypoint_region.hpp"
#include "conformal_pose/propagation/ellipsoid.hpp"
#include "conformal_pose/propagation/joint_region.hpp"
#include "conformal_pose/propagation/pose_covariance.hpp"
#include "conformal_pose/rotation/parameterization.hpp"
#include "conformal_pose/rotation/symmetry.hpp"

namespace conformal_pose {

/// How the pose region is sized from the propagated covariance (see the file comment for each).
/// Unit and Linearized need no calibration; PoseConformal, Joint and JointProduct take scales
/// calibrated on ground-truth poses (is_calibrated).
enum class RegionRule { Unit, Linearized, PoseConformal, Joint, JointProduct };
/// The front ends' names (core/names.hpp: from_string<RegionRule>, enum_choices<RegionRule>).
/// The unnamed RegionRule parameter is a tag selecting this overload.
/// @return the five (rule, name) pairs, e.g. (PoseConformal, "pose-conformal").
constexpr std::array<EnumName<RegionRule>, 5> enum_names(RegionRule) {
  return {{{RegionRule::Unit, "unit"},
           {RegionRule::Linearized, "linearized"},
           {RegionRule::PoseConformal, "pose-conformal"},
           {RegionRule::Joint, "joint"},
           {RegionRule::JointProduct, "joint-product"}}};
}
/// Front-end name of a rule.
/// @param r the rule.
/// @return its name in enum_names, e.g. "joint-product"; "unknown" for a value outside the enum.
inline const char* to_string(RegionRule r) { return name_in(enum_names(r), r); }
/// Whether rule `r` takes scales calibrated on ground-truth poses (calibrate_pose_scales).
/// @param r the rule.
/// @return true for PoseConformal, Joint and JointProduct.
constexpr bool is_calibrated(RegionRule r) {
  return r == RegionRule::PoseConformal || r == RegionRule::Joint || r == RegionRule::JointProduct;
}

/// Outcome of make_pose_region (PoseRegion::status). Success: a bounded region; Unbounded: a region
/// that holds every pose; the others: no region.
enum class PoseRegionStatus {
  Success,     ///< a bounded region was made
  Unbounded,   ///< a keypoint region or pose scale is infinite, or the volume overflows: all of R^3
  NotRun,      ///< no region was made (the estimate it would be about failed)
  Singular,    ///< the rotation chart is singular at the estimate (Euler pitch = +-90)
  Degenerate,  ///< a propagated block is not positive definite (J rank-deficient)
};
/// Lower-case human-readable name of a status, for logs and error messages.
/// @param s the status.
/// @return a static string such as "singular rotation chart"; "unknown" for a value outside the enum.
inline const char* to_string(PoseRegionStatus s) {
  switch (s) {
    case PoseRegionStatus::Success: return "success";
    case PoseRegionStatus::Unbounded: return "unbounded";
    case PoseRegionStatus::Singular: return "singular rotation chart";
    case PoseRegionStatus::Degenerate: return "degenerate covariance";
    case PoseRegionStatus::NotRun: return "not run";
  }
  return "unknown";
}

/// Rule and calibrated scales for make_pose_region, with the singularity thresholds. Only the
/// scales of the chosen rule are read (and checked by check_pose_region_options).
struct PoseRegionOptions {
  RegionRule rule = RegionRule::Unit;  ///< sizing rule; default Unit (the paper's, uncalibrated)
  PoseScales scales{};               ///< used by PoseConformal only
  JointScale joint_scale{};          ///< used by Joint only (calibrate_joint_scale)
  PoseScales joint_product_scales{}; ///< used by JointProduct only (calibrate_joint_product_scales)
  bool linearized_min_volume = true;  ///< refine p_n towards the min-volume outer ellipsoid
  /// A rotation region that may come closer than this to the chart's singularity (its centre's
  /// margin minus its largest semi-axis, in degrees) is flagged near_singularity; unbounded ones too.
  double singularity_warning_deg = 5.0;
  /// Closer than this (degrees) the chart counts as singular: status Singular, no region. Floating
  /// point never lands exactly on pitch = 90, so "at" the singularity needs a tolerance.
  double singular_below_deg = 1e-6;
};

/// Throws invalid_argument, naming the value, unless the scales of `o.rule` are usable: positive
/// (+inf allowed: an unbounded region), and for Joint block weights positive and finite. Misuse
/// whatever the data: make_pose_region checks it first, before any early return, and the batch
/// pipelines once per batch.
/// @param o the options to check; only the scales of o.rule are looked at.
inline void check_pose_region_options(const PoseRegionOptions& o) {
  const auto pair = [](const char* what, double rotation, double translation) {
    return std::string(what) + "; got rotation " + detail::to_string(rotation) + ", translation " +
           detail::to_string(translation);
  };
  if (o.rule == RegionRule::PoseConformal && (!(o.scales.rotation > 0.0) || !(o.scales.translation > 0.0)))
    detail::throw_invalid(pair("pose-conformal scales must be positive (+inf allowed)", o.scales.rotation,
                               o.scales.translation));
  if (o.rule == RegionRule::Joint) {
    const JointScale& j = o.joint_scale;
    if (!(j.scale > 0.0)) detail::throw_invalid("joint scale must be positive (+inf allowed)", j.scale);
    if (!(j.rotation_weight > 0.0) || !std::isfinite(j.rotation_weight) || !(j.translation_weight > 0.0) ||
        !std::isfinite(j.translation_weight))
      detail::throw_invalid(pair("joint block weights must be positive and finite", j.rotation_weight,
                                 j.translation_weight));
  }
  if (o.rule == RegionRule::JointProduct &&
      (!(o.joint_product_scales.rotation > 0.0) || !(o.joint_product_scales.translation > 0.0)))
    detail::throw_invalid(pair("joint-product scales must be positive (+inf allowed)", o.joint_product_scales.rotation,
                               o.joint_product_scales.translation));
}

/// A pose confidence region about an estimate: a rotation ellipsoid in Param coordinates (deg), a
/// translation ellipsoid (m) and, for the Joint rule, the 6-D ellipsoid; with membership tests.
/// Made by make_pose_region (or stored_pose_region); default-constructed it is NotRun.
/// @tparam Param the rotation parameterization (rotation/parameterization.hpp), e.g. Tangent.
template <class Param>
struct PoseRegion {
  /// Compile-time check that Param fulfils the rotation parameterization contract (a static_assert
  /// macro, listed here only because the documentation tool takes it for a member).
  CONFORMAL_POSE_CHECK_ROTATION_PARAMETERIZATION(Param);
  PoseRegionStatus status = PoseRegionStatus::NotRun;  ///< Success, Unbounded, or why there is no region
  std::string message = "not run";  ///< empty on Success; otherwise why
  RegionRule rule = RegionRule::Unit;  ///< the rule the region was sized with
  Pose<double> pose;           ///< the estimate: the regions' centre
  Ellipsoid3 rotation;         ///< in Param coordinates, degrees; center = Param::center(R_hat)
  Ellipsoid3 translation;      ///< metres; center = t_hat
  Matrix6d covariance = Matrix6d::Zero();  ///< Sigma_y in (Param deg, m)
  /// The 6-D region of the Joint rule (centre = (Param::center(R_hat), t_hat)); for the other rules
  /// only its centre is set and contains() tests the two blocks.
  Ellipsoid6 joint;
  /// Param::singularity_margin_deg at the estimate, degrees (+inf for Tangent).
  double singularity_margin_deg = std::numeric_limits<double>::infinity();
  /// The rotation region may come within PoseRegionOptions::singularity_warning_deg of the chart's
  /// singularity (always set for an unbounded region of a chart that has one).
  bool near_singularity = false;

  /// A bounded region was made (Success). Unbounded, Singular, Degenerate and NotRun are not ok.
  /// @return true when status == PoseRegionStatus::Success.
  bool ok() const { return status == PoseRegionStatus::Success; }
  /// The region is all of R^3 (infinite quantile or scale, overflowing volume): it holds every pose.
  /// @return true when status == PoseRegionStatus::Unbounded.
  bool unbounded() const { return status == PoseRegionStatus::Unbounded; }
  /// A region exists, bounded or not: what membership tests need (an unbounded one contains all).
  /// @return ok() || unbounded().
  bool formed() const { return ok() || unbounded(); }

  /// Rotation coordinates of R relative to the estimate (what the ellipsoid is about).
  /// @param R a rotation (e.g. ground truth), 3x3.
  /// @return Param::error(R, R_hat), degrees.
  Eigen::Vector3d rotation_offset(const Eigen::Matrix3d& R) const { return Param::error(R, pose.R); }
  /// Whether rotation R lies in the rotation ellipsoid.
  /// @param R a rotation (e.g. ground truth), 3x3.
  /// @return false unless formed(); true for any R when the rotation block's scale is +inf (every
  ///   Unbounded region except a PoseConformal one whose translation scale alone is infinite).
  bool contains_rotation(const Eigen::Matrix3d& R) const { return formed() && rotation.contains_offset(rotation_offset(R)); }
  /// Whether translation t lies in the translation ellipsoid.
  /// @param t a translation (e.g. ground truth), m.
  /// @return false unless formed(); true for any t when the translation block's scale is +inf
  ///   (every Unbounded region except a PoseConformal one whose rotation scale alone is infinite).
  bool contains_translation(const Eigen::Vector3d& t) const { return formed() && translation.contains_offset(t - pose.t); }
  /// The 6-D offset (Param::error(R, R_hat), t - t_hat) the joint ellipsoid is about.
  /// @param p a pose (e.g. ground truth).
  /// @return (rotation offset [deg], translation offset [m]).
  Vector6d pose_offset(const Pose<double>& p) const {
    Vector6d d;
    d << rotation_offset(p.R), p.t - pose.t;
    return d;
  }
  /// The whole pose: in the 6-D ellipsoid for the Joint rule, in both blocks otherwise.
  /// @param p a pose (e.g. ground truth).
  /// @return true when p lies in the region; false unless formed().
  bool contains(const Pose<double>& p) const {
    if (rule == RegionRule::Joint) return formed() && joint.contains_offset(pose_offset(p));
    return contains_rotation(p.R) && contains_translation(p.t);
  }
  /// sqrt of the Mahalanobis distance of a pose in each block's *shape* (scale ignored).
  /// @param R a rotation, 3x3.
  /// @return sqrt(e^T Shape_R^-1 e), e = rotation_offset(R) (unitless).
  double rotation_radius(const Eigen::Matrix3d& R) const { return std::sqrt(rotation.mahalanobis_squared(rotation_offset(R))); }
  /// Mahalanobis radius of a translation in the translation block's shape (scale ignored).
  /// @param t a translation, m.
  /// @return sqrt(d^T Shape_t^-1 d), d = t - t_hat (unitless).
  double translation_radius(const Eigen::Vector3d& t) const { return std::sqrt(translation.mahalanobis_squared(t - pose.t)); }
};

/// A region as a front end stores it (a batch's arrays): rule `rule` about `estimate`, with the
/// blocks' shapes and scales and, for Joint, the 6-D ellipsoid; status Success, so that the
/// membership tests (contains, contains_rotation, contains_translation) answer as they did on the
/// region that was returned. An unbounded block has scale +inf and holds every offset.
/// @tparam Param the rotation parameterization the blocks were made in.
/// @param rule the rule the region was made with (contains() uses `joint` only for Joint).
/// @param estimate the pose the region is about.
/// @param rotation the rotation block (Param deg).
/// @param translation the translation block (m).
/// @param joint the 6-D ellipsoid (Joint rule only; default unbounded).
/// @return a Success region holding these parts (covariance left zero).
template <class Param>
PoseRegion<Param> stored_pose_region(RegionRule rule, const Pose<double>& estimate, const Ellipsoid3& rotation,
                                     const Ellipsoid3& translation, const Ellipsoid6& joint = Ellipsoid6{}) {
  PoseRegion<Param> r;
  r.status = PoseRegionStatus::Success;
  r.message.clear();
  r.rule = rule;
  r.pose = estimate;
  r.rotation = rotation;
  r.translation = translation;
  r.joint = joint;
  return r;
}

namespace detail {

/// Outer ellipsoid of the Minkowski sum of flat ellipsoids {Q_n} (3x3 PSD).
template <class U = void>
Eigen::Matrix3d minkowski_outer(const std::vector<Deferred<U, Eigen::Matrix3d>>& Q, bool min_volume) {
  using M3 = Deferred<U, Eigen::Matrix3d>;  // deferred to the call (core/common.hpp)
  const std::size_t N = Q.size();
  std::vector<double> p(N, 0.0);
  auto assemble = [&](const std::vector<double>& w) {
    double sum_p = 0.0;
    M3 S = M3::Zero();
    for (std::size_t n = 0; n < N; ++n)
      if (w[n] > 0.0) {
        sum_p += w[n];
        S += Q[n] / w[n];
      }
    return M3(sum_p * S);
  };
  for (std::size_t n = 0; n < N; ++n) p[n] = std::sqrt(std::max(0.0, Q[n].trace()));
  M3 best = assemble(p);
  if (!min_volume) return best;
  // Fixed point of the volume's stationarity condition p_n = sqrt(tr(Q^-1 Q_n)); every iterate is a
  // valid outer ellipsoid, so keep the one of least determinant.
  double best_det = best.determinant();
  for (int it = 0; it < 20 && best_det > 0.0; ++it) {
    const M3 Qi = best.inverse();
    for (std::size_t n = 0; n < N; ++n) p[n] = std::sqrt(std::max(0.0, (Qi * Q[n]).trace()));
    const M3 cand = assemble(p);
    const double det = cand.determinant();
    if (!(det > 0.0) || !(det < best_det * (1.0 - 1e-12))) break;
    best = cand;
    best_det = det;
  }
  return best;
}

}  // namespace detail

namespace detail {

/// Largest eigenvalue of a symmetric 3x3, by Jacobi rotations (core/symmetric_eigen.hpp).
template <class U = void>
double largest_eigenvalue(const Deferred<U, Eigen::Matrix3d>& m) {
  Deferred<U, Eigen::Vector3d> values;
  Deferred<U, Eigen::Matrix3d> vectors;
  symmetric_eigen_jacobi<double, 3>(m, values, vectors);
  return values(2);
}

/// The region from the tangent-chart covariance, computed by `tangent_covariance()` (6x6, rows
/// delta [rad], t [m]; called only once the regions are known bounded), and the tangent Jacobian
/// blocks `J_block(n)` (6x2, for the Linearized rule).
template <class Param, class Covariance, class Block>
PoseRegion<Param> pose_region(const Pose<double>& pose_hat, const Covariance& tangent_covariance, const Block& J_block,
                              const KeypointRegions<double>& regions, const PoseRegionOptions& options) {
  check_pose_region_options(options);
  PoseRegion<Param> out;
  out.status = PoseRegionStatus::Success;
  out.message.clear();
  out.rule = options.rule;
  out.pose = pose_hat;
  out.rotation.center = Param::center(pose_hat.R);
  out.translation.center = pose_hat.t;
  out.joint.center << out.rotation.center, pose_hat.t;
  out.singularity_margin_deg = Param::singularity_margin_deg(pose_hat.R);
  out.near_singularity = out.singularity_margin_deg < options.singularity_warning_deg;

  bool unbounded = false;
  for (const auto& k : regions) unbounded = unbounded || !k.bounded();
  if (unbounded) {
    out.status = PoseRegionStatus::Unbounded;
    out.message = "a keypoint region is the whole plane (infinite conformal quantile): the pose region is unbounded";
    out.rotation.scale = out.translation.scale = out.joint.scale = std::numeric_limits<double>::infinity();
    if (std::isfinite(out.singularity_margin_deg)) out.near_singularity = true;  // all of R^3 reaches it
    return out;
  }
  const Matrix6d A = J_pose_param_tangent<Param>(pose_hat.R);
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
  out.covariance = A * tangent_covariance() * A.transpose();
  out.covariance = (0.5 * (out.covariance + out.covariance.transpose())).eval();
  out.rotation.shape = out.covariance.template topLeftCorner<3, 3>();
  out.translation.shape = out.covariance.template bottomRightCorner<3, 3>();

  if (options.rule == RegionRule::Linearized) {
    std::vector<Eigen::Matrix3d> QR(regions.size()), Qt(regions.size());
    for (std::size_t n = 0; n < regions.size(); ++n) {
      const Deferred<Param, Eigen::Matrix<double, 6, 2>> Jn = A * J_block(n);
      QR[n] = Jn.template topRows<3>() * regions[n].shape() * Jn.template topRows<3>().transpose();
      Qt[n] = Jn.template bottomRows<3>() * regions[n].shape() * Jn.template bottomRows<3>().transpose();
    }
    out.rotation.shape = detail::minkowski_outer(QR, options.linearized_min_volume);
    out.translation.shape = detail::minkowski_outer(Qt, options.linearized_min_volume);
  } else if (options.rule == RegionRule::PoseConformal) {
    out.rotation.scale = options.scales.rotation;
    out.translation.scale = options.scales.translation;
    if (!out.rotation.bounded() || !out.translation.bounded()) {
      out.status = PoseRegionStatus::Unbounded;
      out.message = "pose-conformal scale is infinite (calibration set too small for epsilon)";
      if (std::isfinite(out.singularity_margin_deg)) out.near_singularity = true;
      return out;
    }
  } else if (options.rule == RegionRule::Joint) {
    const JointScale& j = options.joint_scale;
    Deferred<Param, Vector6d> root_w;
    root_w << Eigen::Vector3d::Constant(std::sqrt(j.rotation_weight)),
        Eigen::Vector3d::Constant(std::sqrt(j.translation_weight));
    out.joint.shape = root_w.asDiagonal() * out.covariance * root_w.asDiagonal();
    out.joint.scale = j.scale;
    // The shadows: block shapes stay Sigma_bb (as for every rule), the weight moves into the scale.
    out.rotation.scale = j.scale * j.rotation_weight;
    out.translation.scale = j.scale * j.translation_weight;
    if (!out.joint.bounded()) {
      out.status = PoseRegionStatus::Unbounded;
      out.message = "joint scale is infinite (calibration set too small for epsilon)";
      out.rotation.scale = out.translation.scale = std::numeric_limits<double>::infinity();
      if (std::isfinite(out.singularity_margin_deg)) out.near_singularity = true;
      return out;
    }
  } else if (options.rule == RegionRule::JointProduct) {
    const PoseScales& p = options.joint_product_scales;
    out.rotation.scale = p.rotation;
    out.translation.scale = p.translation;
    if (!out.rotation.bounded() || !out.translation.bounded()) {
      out.status = PoseRegionStatus::Unbounded;
      out.message = "joint-product scale is infinite (calibration set too small for epsilon)";
      out.rotation.scale = out.translation.scale = std::numeric_limits<double>::infinity();
      if (std::isfinite(out.singularity_margin_deg)) out.near_singularity = true;
      return out;
    }
  }
  if (!is_positive_definite(out.rotation.shape) || !is_positive_definite(out.translation.shape) ||
      (options.rule == RegionRule::Joint && !is_positive_definite(out.covariance))) {
    out.status = PoseRegionStatus::Degenerate;
    out.message = "propagated covariance block is not positive definite (rank-deficient Jacobian)";
  } else if (!std::isfinite(out.rotation.volume()) || !std::isfinite(out.translation.volume()) ||
             (options.rule == RegionRule::Joint && !std::isfinite(out.joint.volume()))) {
    // Finite shape and scale whose volume exceeds the double range (a scale of 1e300, keypoint
    // regions of 1e150 px): no usable bound, reported as unbounded rather than as +inf volume.
    out.status = PoseRegionStatus::Unbounded;
    out.message = "region volume overflows the double range (rotation " + detail::to_string(out.rotation.volume()) +
                  ", translation " + detail::to_string(out.translation.volume()) +
                  "): reported as all of R^3";
    out.rotation.scale = out.translation.scale = out.joint.scale = std::numeric_limits<double>::infinity();
    if (std::isfinite(out.singularity_margin_deg)) out.near_singularity = true;
    return out;
  }
  // The warning is about the REGION, not only its centre: the singular set lies at chart distance
  // singularity_margin_deg from the centre, and no point of the ellipsoid is farther from the centre
  // than its largest semi-axis sqrt(c lambda_max), so a region that may come within the warning
  // distance is flagged (a wide region at pitch 70 can cross pitch 90, where Euler angles fold).
  if (std::isfinite(out.singularity_margin_deg) && detail::all_finite(out.rotation.shape)) {
    const double reach = std::sqrt(std::max(0.0, largest_eigenvalue(out.rotation.shape)) * out.rotation.scale);
    if (!(out.singularity_margin_deg - reach >= options.singularity_warning_deg)) out.near_singularity = true;
  }
  return out;
}

}  // namespace detail

/// The pose region from the IFT Jacobian in the tangent chart (rows delta [rad], t [m]).
/// @tparam Param rotation parameterization the region is reported in (e.g. Tangent).
/// @param pose_hat the estimate (the regions' centre).
/// @param J_pose_keypoints IftResult::J_pose_keypoints, 6 x 2N; a column count other than
///   2 x regions or a non-finite entry throws invalid_argument.
/// @param regions N calibrated keypoint regions (px).
/// @param options rule and scales; unusable scales throw invalid_argument.
/// @return the region; status Success, Unbounded, Singular (chart singular at
///   the estimate) or Degenerate (a block not positive definite), with `message` saying why.
template <class Param>
PoseRegion<Param> make_pose_region(const Pose<double>& pose_hat, const Matrix6Xd& J_pose_keypoints,
                                   const KeypointRegions<double>& regions, const PoseRegionOptions& options = {}) {
  if (J_pose_keypoints.cols() != 2 * static_cast<Eigen::Index>(regions.size()))
    detail::throw_invalid("Jacobian columns do not match 2 x keypoint regions", J_pose_keypoints.cols());
  if (!detail::all_finite(J_pose_keypoints)) detail::throw_invalid("IFT Jacobian is not finite");
  return detail::pose_region<Param>(
      pose_hat, [&] { return propagate_covariance(J_pose_keypoints, regions); },
      [&](std::size_t n) { return Eigen::Matrix<double, 6, 2>(J_pose_keypoints.middleCols<2>(2 * static_cast<Eigen::Index>(n))); },
      regions, options);
}

/// The pose region from an IFT result at pose_hat without its J: Sigma = H_inv (sum_n H_yx,n S_n
/// H_yx,n^T) H_inv, which equals sum_n J_n S_n J_n^T (J_n = -H_inv H_yx,n) to rounding, at about half
/// the flops of forming J and propagating it. Works with IftOptions::jacobian = false. Throws
/// invalid_argument unless ift.ok() and its H_yx has 2 x regions columns.
/// @tparam Param rotation parameterization the region is reported in (e.g. Tangent).
/// @param pose_hat the estimate the IFT was taken at (the regions' centre).
/// @param ift a successful IFT result (H_inv and H_yx are read).
/// @param regions N calibrated keypoint regions (px).
/// @param options rule and scales; unusable scales throw invalid_argument.
/// @return the region; status Success, Unbounded, Singular (chart singular at
///   the estimate) or Degenerate (a block not positive definite), with `message` saying why.
template <class Param>
PoseRegion<Param> make_pose_region(const Pose<double>& pose_hat, const IftResult& ift, const KeypointRegions<double>& regions,
                                   const PoseRegionOptions& options = {}) {
  if (!ift.ok()) detail::throw_invalid("make_pose_region: the IFT did not succeed (" + std::string(to_string(ift.status)) + ")");
  if (ift.H_yx.cols() != 2 * static_cast<Eigen::Index>(regions.size()))
    detail::throw_invalid("H_yx columns do not match 2 x keypoint regions", ift.H_yx.cols());
  // H_yx is finite here: the IFT's gradient scale, a sum of its absolute entries, was.
  return detail::pose_region<Param>(
      pose_hat, [&] { return Matrix6d(ift.H_inv * propagate_covariance(ift.H_yx, regions) * ift.H_inv); },
      [&](std::size_t n) {
        return Eigen::Matrix<double, 6, 2>(-ift.H_inv * ift.H_yx.middleCols<2>(2 * static_cast<Eigen::Index>(n)));
      },
      regions, options);
}

/// The record of one calibration instance (calibration/pose_scale_calibration.hpp); uses the
/// propagated covariance (the Unit shapes, and the full 6x6 for the joint rules) whatever rule
/// `region` was built with. A region that is
/// not Success gives an invalid record, which scores +inf (conservative).
/// @param region the region made for this calibration instance (any rule).
/// @param pose_gt the ground-truth pose of the instance.
/// @return the record: shapes (deg^2, m^2) and true errors (deg, m), or valid == false.
template <class Param>
PoseCalibrationRecord make_pose_calibration_record(const PoseRegion<Param>& region, const Pose<double>& pose_gt) {
  PoseCalibrationRecord r;
  r.valid = region.status == PoseRegionStatus::Success;
  if (!r.valid) return r;
  r.shape_rotation = region.covariance.template topLeftCorner<3, 3>();
  r.shape_translation = region.covariance.template bottomRightCorner<3, 3>();
  r.shape_pose = region.covariance;
  r.error_rotation = region.rotation_offset(pose_gt.R);
  r.error_translation = pose_gt.t - region.pose.t;
  return r;
}

/// The record of one calibration instance of a symmetric object: as above against pose_gt, plus
/// the errors against its other equivalents pose_gt * S (PoseCalibrationRecord::equivalent_errors),
/// so that every pose score is the min over the equivalents (rotation/symmetry.hpp says why that
/// keeps the guarantee). A trivial group gives exactly the record above.
/// @param region the region made for this calibration instance (any rule).
/// @param pose_gt the annotated pose of the instance.
/// @param symmetries the object's symmetry group.
/// @return the record, or valid == false when the region is not Success.
template <class Param>
PoseCalibrationRecord make_pose_calibration_record(const PoseRegion<Param>& region, const Pose<double>& pose_gt,
                                                   const SymmetryGroup& symmetries) {
  PoseCalibrationRecord r = make_pose_calibration_record(region, pose_gt);
  if (!r.valid || symmetries.trivial()) return r;
  const std::vector<Pose<double>> equivalents = symmetries.equivalent_poses(pose_gt);
  r.equivalent_errors.reserve(equivalents.size() - 1);
  for (std::size_t k = 1; k < equivalents.size(); ++k) {
    Vector6d e;
    e << region.rotation_offset(equivalents[k].R), equivalents[k].t - region.pose.t;
    r.equivalent_errors.push_back(e);
  }
  return r;
}

/// Coverage of a symmetric object: whether SOME equivalent pose * S of the truth lies in each part.
struct EquivalentCoverage {
  bool rotation = false;     ///< some equivalent's rotation is in the rotation block
  bool translation = false;  ///< some equivalent's translation is in the translation block
  bool pose = false;         ///< some equivalent is in the whole region (6-D for Joint, both blocks otherwise)
};

/// The coverage events of a symmetric object, each "some equivalent pose * S is inside": per block
/// (the PoseConformal guarantee) and for the whole pose (Joint, JointProduct). The blocks may be
/// covered by different equivalents; `pose` needs one equivalent in both. A trivial group gives
/// contains_rotation, contains_translation and contains of `pose` itself.
/// @param region a pose region (any rule).
/// @param pose the annotated pose.
/// @param symmetries the object's symmetry group.
/// @return the three events; all false when the region is not formed.
template <class Param>
EquivalentCoverage covers_equivalent(const PoseRegion<Param>& region, const Pose<double>& pose,
                                     const SymmetryGroup& symmetries) {
  EquivalentCoverage c;
  for (const Pose<double>& p : symmetries.equivalent_poses(pose)) {
    c.rotation = c.rotation || region.contains_rotation(p.R);
    c.translation = c.translation || region.contains_translation(p.t);
    c.pose = c.pose || region.contains(p);
  }
  return c;
}

/// The compiled mode's instances of this header (core/common.hpp), defined in src/propagation.cpp:
/// the rules' eigen-solvers, and both make_pose_region overloads in chart Param (one of
/// CONFORMAL_POSE_FOR_EACH_BUILTIN_CHART). `prefix` is `extern` or empty, as in
/// CONFORMAL_POSE_IFT_INSTANCES.
#define CONFORMAL_POSE_POSE_REGION_INSTANCES(prefix)                                                       \
  prefix template Eigen::Matrix3d detail::minkowski_outer<void>(const std::vector<Eigen::Matrix3d>&, bool); \
  prefix template double detail::largest_eigenvalue<void>(const Eigen::Matrix3d&);
/// One chart's make_pose_region instances (see CONFORMAL_POSE_POSE_REGION_INSTANCES).
#define CONFORMAL_POSE_POSE_REGION_CHART_INSTANCES(prefix, Param)                                             \
  prefix template PoseRegion<Param> make_pose_region<Param>(const Pose<double>&, const Matrix6Xd&,          \
                                                            const KeypointRegions<double>&,                   \
                                                            const PoseRegionOptions&);                        \
  prefix template PoseRegion<Param> make_pose_region<Param>(const Pose<double>&, const IftResult&,          \
                                                            const KeypointRegions<double>&,                   \
                                                            const PoseRegionOptions&);
#if CONFORMAL_POSE_EXTERN_INSTANCES
CONFORMAL_POSE_POSE_REGION_INSTANCES(extern)
CONFORMAL_POSE_FOR_EACH_BUILTIN_CHART_WITH(CONFORMAL_POSE_POSE_REGION_CHART_INSTANCES, extern)
#endif

}  // namespace conformal_pose
