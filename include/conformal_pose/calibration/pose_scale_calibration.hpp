/// @file
/// The PoseConformal scales (docs/design.md 2.8): on a calibration set with ground-truth poses,
/// s_i = d_i^T Shape_i^-1 d_i per block (rotation, translation), with d_i the true pose error and
/// Shape_i the propagated covariance block, and c_b = the exact conformal quantile of the s_i.
/// Coverage >= 1 - eps per block, finite-sample, whatever the nonlinearity of the estimator. The
/// records come from pose regions (propagation/pose_region.hpp: make_pose_calibration_record).
///
/// The joint rules (docs/design.md 9) use the same records, with the full 6x6 shape and the 6-D error:
///  - Joint: s_i = d_i^T Sigma'_i^-1 d_i, d_i = (rotation error, t_gt - t_hat) in (chart deg, m),
///    Sigma'_i = D Sigma_i D, D = diag(sqrt(w_R) I3, sqrt(w_t) I3); c = exact conformal quantile of s.
///    P(d in {d^T Sigma'^-1 d <= c}) >= 1 - eps for the whole pose, finite-sample.
///    Block weights w_b: by default fitted on a held-out part (the first floor(n/2) records) as the
///    median of that block's score (over the chi^2_3 median), and c is taken on the rest only.
///    Why rescale (measured, see calibrate_joint_scale): without it the 6-D score of an instance is
///    dominated by the block whose shape is the more optimistic one (its s_b is larger), so c is
///    set by that block alone and the OTHER block's projection, at the same c, swells by the ratio of
///    the two blocks' mis-scalings. With w_b that ratio is removed first; the price is a quantile
///    on n - floor(n/2) records, whose conservative rank k/(m+1) costs < 1/(m+1) in coverage.
///    w_b are a function of the held-out records only, so the remaining records and a test instance
///    stay exchangeable and the guarantee holds exactly (rank band on m = n - floor(n/2)).
///  - JointProduct: u_i = max(s_R,i / m_R, s_t,i / m_t) with m_b fitted on the same held-out part,
///    c = exact conformal quantile of u on the rest; block scales c m_R, c m_t. A test pose has u <= c
///    iff both blocks hold it, so P(both) >= 1 - eps, finite-sample.
/// With fewer than 2 records nothing is held out and w_b = m_b = 1 (a constant: still valid).
///
/// Read next: `conformal_pose/pipeline/pose_calibration.hpp` (the loop that makes the records from
/// an estimator) and `conformal_pose/propagation/pose_region.hpp` (the regions these scales size).
#pragma once

#include <cmath>
#include <algorithm>
#include <cstddef>
#include <limits>
#include <vector>

#include <Eigen/Cholesky>
#include <Eigen/Core>

#include "conformal_pose/calibration/conformal_quantile.hpp"
#include "conformal_pose/core/common.hpp"
#include "conformal_pose/core/types.hpp"

namespace conformal_pose {

/// Per-block scales c_R, c_t for the PoseConformal rule (from calibrate_pose_scales).
/// Default 1: the Unit rule's shapes unscaled; +inf: that block's region is the whole space.
struct PoseScales {
  double rotation = 1.0;     ///< c_R: multiplies the rotation shape (deg^2), unitless
  double translation = 1.0;  ///< c_t: multiplies the translation shape (m^2), unitless
};

/// One calibration instance for the PoseConformal rule: the Unit-rule shapes and the true errors.
struct PoseCalibrationRecord {
  bool valid = false;  ///< false if the pipeline failed on this instance: it scores +inf (conservative)
  Eigen::Matrix3d shape_rotation = Eigen::Matrix3d::Identity();     ///< Unit-rule rotation shape, deg^2, SPD
  Eigen::Matrix3d shape_translation = Eigen::Matrix3d::Identity();  ///< Unit-rule translation shape, m^2, SPD
  Eigen::Vector3d error_rotation = Eigen::Vector3d::Zero();     ///< Param::error(R_gt, R_hat), degrees
  Eigen::Vector3d error_translation = Eigen::Vector3d::Zero();  ///< t_gt - t_hat, metres
  /// The full propagated covariance Sigma_y in (chart deg, m), rotation-translation correlation
  /// included (the joint rules). Zero means "not given" (a record made by hand with the two blocks
  /// only): pose_shape() then falls back to blockdiag(shape_rotation, shape_translation).
  Matrix6d shape_pose = Matrix6d::Zero();
  /// For a symmetric object, the errors against the other equivalent poses T_gt * S (S != identity;
  /// rotation/symmetry.hpp), each as error(): every score below is then the min over error() and
  /// these (per block for PoseConformal, of the 6-D form for Joint, of the max for JointProduct),
  /// so that SOME equivalent is covered with probability >= 1 - eps. Empty: the scores are as without.
  std::vector<Vector6d> equivalent_errors = {};

  /// The 6x6 shape the joint rules use, (chart deg, m).
  /// @return shape_pose if it is nonzero, else blockdiag(shape_rotation, shape_translation).
  Matrix6d pose_shape() const {
    if (!shape_pose.isZero(0.0)) return shape_pose;
    Matrix6d S = Matrix6d::Zero();
    S.topLeftCorner<3, 3>() = shape_rotation;
    S.bottomRightCorner<3, 3>() = shape_translation;
    return S;
  }
  /// The 6-D true error (rotation chart error, then t_gt - t_hat).
  /// @return (error_rotation [deg], error_translation [m]).
  Vector6d error() const {
    Vector6d d;
    d << error_rotation, error_translation;
    return d;
  }
};

/// The Joint rule's calibrated region parameters: {d : d^T (D Sigma D)^-1 d <= scale},
/// D = diag(sqrt(rotation_weight) I3, sqrt(translation_weight) I3). Its projections onto the blocks
/// are the block shapes Sigma_bb at scales scale * weight_b. scale = +inf: the region is all of R^6.
struct JointScale {
  double scale = 1.0;               ///< c: bound on the weighted 6-D Mahalanobis form; +inf = all of R^6
  double rotation_weight = 1.0;     ///< w_R, unitless (1: no rescaling of the rotation block)
  double translation_weight = 1.0;  ///< w_t, unitless (1: no rescaling of the translation block)
};

/// Options of calibrate_joint_scale().
struct JointCalibrationOptions {
  /// Joint only: rescale the blocks by weights fitted on a held-out part first (the kept default,
  /// see the file comment). JointProduct always holds out (its normalisation needs it).
  bool prescale_blocks = true;
  QuantileRule rule = QuantileRule::Exact;  ///< rank rule of the quantile
};

/// Result of calibrate_joint_scale(): the Joint rule's region parameters and how they were found.
struct JointScaleCalibration {
  double epsilon = 0.1;        ///< error rate eps: whole-pose coverage >= 1 - eps
  std::size_t n = 0;           ///< all records
  std::size_t held_out = 0;    ///< records used for the block weights only (the first ones)
  ConformalQuantile<double> quantile;  ///< on the n - held_out others
  JointScale parameters{std::numeric_limits<double>::infinity(), 1.0, 1.0};  ///< PoseRegionOptions::joint_scale
  bool finite = false;         ///< the quantile is finite (parameters.scale < +inf)
  std::size_t invalid = 0;     ///< records with valid == false, held-out ones included (scored +inf)
};

/// Result of calibrate_joint_product_scales(): the JointProduct rule's block scales.
struct JointProductCalibration {
  double epsilon = 0.1;      ///< error rate eps: P(both blocks covered) >= 1 - eps
  std::size_t n = 0;         ///< all records
  std::size_t held_out = 0;  ///< leading records used for m_R, m_t only (floor(n/2); 0 below n = 2)
  /// @var normalization_rotation
  /// m_R: median rotation-block score s_R of the held-out records over the chi^2_3 median
  /// (2.366), unitless; 1 when nothing is held out or the median is not finite and positive.
  /// @var normalization_translation
  /// m_t: the same for the translation block's s_t.
  double normalization_rotation = 1.0, normalization_translation = 1.0;
  ConformalQuantile<double> quantile;  ///< of max(s_R / m_R, s_t / m_t) on the n - held_out others
  PoseScales scales{std::numeric_limits<double>::infinity(), std::numeric_limits<double>::infinity()};  ///< c m_R, c m_t
  bool finite = false;       ///< the quantile and both block scales are finite
  std::size_t invalid = 0;   ///< records with valid == false, held-out ones included (scored +inf)
};

/// Result of calibrate_pose_scales(): the PoseConformal per-block scales, plus the joint rules'
/// calibrations from the same records.
struct PoseScaleCalibration {
  double epsilon = 0.1;  ///< error rate eps: per-block coverage >= 1 - eps
  std::size_t n = 0;     ///< number of records
  /// @var rotation
  /// Quantile of the rotation-block scores s_R,i = d_R,i^T Shape_R,i^-1 d_R,i (unitless); c_R.
  /// @var translation
  /// Quantile of the translation-block scores s_t,i = d_t,i^T Shape_t,i^-1 d_t,i (unitless); c_t.
  ConformalQuantile<double> rotation, translation;
  PoseScales scales;  ///< c_R, c_t (for PoseRegionOptions::scales); +inf where not finite
  bool finite = false;  ///< both block quantiles are finite
  std::size_t invalid = 0;  ///< calibration instances on which the pipeline failed (scored +inf)
  JointScaleCalibration joint;            ///< the Joint rule, from the same records
  JointProductCalibration joint_product;  ///< the JointProduct rule, from the same records
};

namespace detail {

inline double finite_or_inf(double v) { return std::isfinite(v) && v >= 0.0 ? v : std::numeric_limits<double>::infinity(); }

/// d^T S^-1 d; +inf when S is not positive definite or the result is not finite.
template <int N>
double mahalanobis_or_inf(const Eigen::Matrix<double, N, N>& S, const Eigen::Matrix<double, N, 1>& d) {
  if (!all_finite(S) || !all_finite(d)) return std::numeric_limits<double>::infinity();
  const Eigen::LLT<Eigen::Matrix<double, N, N>> llt(S);
  if (llt.info() != Eigen::Success) return std::numeric_limits<double>::infinity();
  return finite_or_inf(d.dot(llt.solve(d)));
}

/// Per-block scores (s_R, s_t) of a record against error e (rotation, translation).
template <class = void>
Eigen::Vector2d block_scores_of(const PoseCalibrationRecord& r, const Vector6d& e) {
  return Eigen::Vector2d(mahalanobis_or_inf<3>(r.shape_rotation, Eigen::Vector3d(e.head<3>())),
                         mahalanobis_or_inf<3>(r.shape_translation, Eigen::Vector3d(e.tail<3>())));
}

/// Per-block scores (s_R, s_t) of a record, each the min over its equivalents; +inf for an invalid one.
template <class = void>
Eigen::Vector2d block_scores(const PoseCalibrationRecord& r) {
  const double inf = std::numeric_limits<double>::infinity();
  if (!r.valid) return Eigen::Vector2d(inf, inf);
  Eigen::Vector2d s = block_scores_of(r, r.error());
  for (const Vector6d& e : r.equivalent_errors) s = s.cwiseMin(block_scores_of(r, e));
  return s;
}

/// How many leading records fit the block weights / normalisations: floor(n/2), none below n = 2.
inline std::size_t joint_held_out(std::size_t n) { return n < 2 ? 0 : n / 2; }

/// A block's normalisation from the held-out records: median of its score over the chi^2_3 median
/// (2.366), so that 1 means "the shape is right". Not finite or not positive: 1 (a constant).
template <class = void>
double block_normalization(const std::vector<PoseCalibrationRecord>& records, std::size_t held_out, int block) {
  if (held_out == 0) return 1.0;
  std::vector<double> s;
  s.reserve(held_out);
  for (std::size_t i = 0; i < held_out; ++i) s.push_back(block_scores(records[i])(block));
  auto mid = s.begin() + static_cast<std::ptrdiff_t>((held_out - 1) / 2);
  std::nth_element(s.begin(), mid, s.end());
  const double m = *mid / 2.365973884375338;
  return std::isfinite(m) && m > 0.0 ? m : 1.0;
}

}  // namespace detail

/// The Joint rule's scale (see the file comment). Throws on an empty set or eps outside (0, 1).
/// @param records calibration records, in an order independent of the data (the first floor(n/2)
///   are held out for the weights when options.prescale_blocks); invalid ones score +inf.
/// @param epsilon error rate in (0, 1).
/// @param options block prescaling on/off and the quantile's rank rule.
/// @return scale, weights and quantile; finite == false when the kept records are too few for
///   1 - eps or the selected score is +inf.
/// @throws conformal_pose::invalid_argument for an empty `records` or eps outside (0, 1).
template <class = void>
JointScaleCalibration calibrate_joint_scale(const std::vector<PoseCalibrationRecord>& records, double epsilon,
                                            const JointCalibrationOptions& options = {}) {
  check_epsilon(epsilon);
  if (records.empty()) detail::throw_invalid("pose calibration set is empty (n = 0)");
  JointScaleCalibration c;
  c.epsilon = epsilon;
  c.n = records.size();
  c.held_out = options.prescale_blocks ? detail::joint_held_out(c.n) : 0;
  JointScale w;
  w.rotation_weight = detail::block_normalization(records, c.held_out, 0);
  w.translation_weight = detail::block_normalization(records, c.held_out, 1);
  Vector6d d_inv;  // D^-1: s' = (D^-1 d)^T Sigma^-1 (D^-1 d)
  d_inv << Eigen::Vector3d::Constant(1.0 / std::sqrt(w.rotation_weight)),
      Eigen::Vector3d::Constant(1.0 / std::sqrt(w.translation_weight));
  std::vector<double> s;
  s.reserve(c.n - c.held_out);
  for (std::size_t i = c.held_out; i < c.n; ++i) {
    const PoseCalibrationRecord& r = records[i];
    if (!r.valid) {
      ++c.invalid;
      s.push_back(std::numeric_limits<double>::infinity());
      continue;
    }
    const Matrix6d shape = r.pose_shape();
    double a = detail::mahalanobis_or_inf<6>(shape, Vector6d(r.error().cwiseProduct(d_inv)));
    for (const Vector6d& e : r.equivalent_errors)
      a = std::min(a, detail::mahalanobis_or_inf<6>(shape, Vector6d(e.cwiseProduct(d_inv))));
    s.push_back(a);
  }
  for (std::size_t i = 0; i < c.held_out; ++i) c.invalid += records[i].valid ? 0 : 1;
  c.quantile = conformal_quantile(s, epsilon, options.rule);
  w.scale = c.quantile.finite ? c.quantile.quantile : std::numeric_limits<double>::infinity();
  c.parameters = w;
  c.finite = c.quantile.finite;
  return c;
}

/// The JointProduct rule's block scales (see the file comment). Throws on an empty set or eps outside (0, 1).
/// @param records calibration records (the first floor(n/2) fit m_R, m_t); invalid ones score +inf.
/// @param epsilon error rate in (0, 1).
/// @param rule rank rule of the quantile.
/// @return block scales c m_R, c m_t (+inf where not finite) and the quantile behind them.
/// @throws conformal_pose::invalid_argument for an empty `records` or eps outside (0, 1).
template <class = void>
JointProductCalibration calibrate_joint_product_scales(const std::vector<PoseCalibrationRecord>& records,
                                                       double epsilon, QuantileRule rule = QuantileRule::Exact) {
  check_epsilon(epsilon);
  if (records.empty()) detail::throw_invalid("pose calibration set is empty (n = 0)");
  JointProductCalibration c;
  c.epsilon = epsilon;
  c.n = records.size();
  c.held_out = detail::joint_held_out(c.n);
  c.normalization_rotation = detail::block_normalization(records, c.held_out, 0);
  c.normalization_translation = detail::block_normalization(records, c.held_out, 1);
  std::vector<double> u;
  u.reserve(c.n - c.held_out);
  for (std::size_t i = 0; i < c.n; ++i) {
    if (!records[i].valid) ++c.invalid;
    if (i < c.held_out) continue;
    // The same equivalent must hold both blocks: the min over equivalents of the max.
    const PoseCalibrationRecord& r = records[i];
    const auto product_score = [&](const Eigen::Vector2d& sb) {
      return std::max(sb(0) / c.normalization_rotation, sb(1) / c.normalization_translation);
    };
    double a = std::numeric_limits<double>::infinity();
    if (r.valid) {
      a = product_score(detail::block_scores_of(r, r.error()));
      for (const Vector6d& e : r.equivalent_errors) a = std::min(a, product_score(detail::block_scores_of(r, e)));
    }
    u.push_back(a);
  }
  c.quantile = conformal_quantile(u, epsilon, rule);
  c.finite = c.quantile.finite;
  const double q = c.finite ? c.quantile.quantile : std::numeric_limits<double>::infinity();
  c.scales.rotation = detail::finite_or_inf(q * c.normalization_rotation);
  c.scales.translation = detail::finite_or_inf(q * c.normalization_translation);
  c.finite = c.finite && std::isfinite(c.scales.rotation) && std::isfinite(c.scales.translation);
  return c;
}

/// c_b = conformal quantile (rule `rule`) of s_i = d_i^T Shape_i^-1 d_i, per block. Since the keypoint
/// quantile q scales every Shape_i by the same factor, c_b Shape is independent of q: one split
/// serves both calibrations without breaking exchangeability. Also runs calibrate_joint_scale()
/// (prescaled, same rule) and calibrate_joint_product_scales() on the same records.
/// @param records calibration records, one per instance; invalid ones (and non-finite scores) score +inf.
/// @param epsilon error rate in (0, 1).
/// @param rule rank rule of every quantile.
/// @return per-block quantiles and scales, plus the joint rules' results.
/// @throws conformal_pose::invalid_argument for an empty `records` or eps outside (0, 1).
template <class = void>
PoseScaleCalibration calibrate_pose_scales(const std::vector<PoseCalibrationRecord>& records, double epsilon,
                                           QuantileRule rule = QuantileRule::Exact) {
  check_epsilon(epsilon);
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
    // A shape that is not positive definite scores +inf (not covered), as in the joint rules: an
    // LDLT of it would give a finite, meaningless or negative score.
    const Eigen::Vector2d s = detail::block_scores(r);
    sR.push_back(s(0));
    st.push_back(s(1));
  }
  c.epsilon = epsilon;
  c.n = records.size();
  c.rotation = conformal_quantile(sR, epsilon, rule);
  c.translation = conformal_quantile(st, epsilon, rule);
  c.scales.rotation = c.rotation.quantile;
  c.scales.translation = c.translation.quantile;
  c.finite = c.rotation.finite && c.translation.finite;
  JointCalibrationOptions jo;
  jo.rule = rule;
  c.joint = calibrate_joint_scale(records, epsilon, jo);
  c.joint_product = calibrate_joint_product_scales(records, epsilon, rule);
  return c;
}

/// The compiled mode's instances of this header (core/common.hpp), defined in src/calibration.cpp.
/// `prefix` is `extern` or empty, as in CONFORMAL_POSE_IFT_INSTANCES (ift/ift.hpp).
#define CONFORMAL_POSE_POSE_SCALE_CALIBRATION_INSTANCES(prefix)                                                 \
  prefix template JointScaleCalibration calibrate_joint_scale<>(const std::vector<PoseCalibrationRecord>&,   \
                                                                double, const JointCalibrationOptions&);     \
  prefix template JointProductCalibration calibrate_joint_product_scales<>(                                  \
      const std::vector<PoseCalibrationRecord>&, double, QuantileRule);                                      \
  prefix template PoseScaleCalibration calibrate_pose_scales<>(const std::vector<PoseCalibrationRecord>&,    \
                                                               double, QuantileRule);
#if CONFORMAL_POSE_EXTERN_INSTANCES
CONFORMAL_POSE_POSE_SCALE_CALIBRATION_INSTANCES(extern)
#endif

}  // namespace conformal_pose
