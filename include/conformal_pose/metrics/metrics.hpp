/// @file
/// The evaluation metrics of the paper (sec. 4.2): Acc, eta_kpt, region radius, eta_R / eta_t with the
/// volume threshold tau, V_R / V_t, eta_pose (docs/design.md 9: rotation AND translation covered), plus Clopper-
/// Pearson binomial intervals to judge coverage figures.
///
/// Every function is pure. Pose-region membership and volumes are computed elsewhere (propagation/,
/// baselines/); the metrics receive them as booleans and numbers, so that each method is scored by the
/// same rule. Rotation differences for membership (Euler angles wrapped into (-180, 180], docs/design.md
/// 2.5) come from rotation/euler_zyx.hpp, not from here.
///
/// Read next: `conformal_pose/propagation/pose_region.hpp` (the pose regions whose membership and
/// volumes an InstanceRecord carries) and `conformal_pose/keypoints/keypoint_region.hpp` (the
/// keypoint regions the keypoint metrics read).
#pragma once

#include <cmath>
#include <cstddef>
#include <limits>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "conformal_pose/camera/camera_contract.hpp"
#include "conformal_pose/core/common.hpp"
#include "conformal_pose/core/pose.hpp"
#include "conformal_pose/keypoints/keypoint_region.hpp"

namespace conformal_pose {

// ---------------------------------------------------------------------------------------------
// Accuracy (paper sec. 4.2, "keypoint reprojection accuracy" after PVNet, Peng et al. 2019).

/// Threshold of the Acc metric, pixels.
inline constexpr double kAccuracyThresholdPx = 5.0;

/// Mean over keypoints of || pi(R z_n + t) - x_gt,n || (pixels) under an estimated `pose`.
/// A keypoint behind the camera under `pose` makes the error +infinity (the estimate is unusable, and
/// `accurate` then says false) rather than a meaningless finite number.
/// Throws invalid_argument on empty or mismatched inputs or a non-finite pose.
/// @tparam Points3 indexable container of Eigen 3-vectors with size() (std::vector, ...).
/// @tparam Points2 indexable container of Eigen 2-vectors with size().
/// @param camera camera model (camera/camera_contract.hpp): camera(p_cam) gives pixels.
/// @param pose estimated object-to-camera pose (R, t in m): p_cam = R z + t.
/// @param keypoints_3d model keypoints z_n in the object frame, m; N >= 1.
/// @param keypoints_2d_gt ground-truth image keypoints x_gt,n, px; same N and order.
/// @return mean reprojection error in px; +inf if some keypoint has camera depth <= 0.
/// @throws conformal_pose::invalid_argument for N = 0, a size mismatch or a non-finite R or t.
template <class Camera, class Scalar, class Points3, class Points2>
Scalar mean_reprojection_error_px(const Camera& camera, const Pose<Scalar>& pose, const Points3& keypoints_3d,
                                  const Points2& keypoints_2d_gt) {
  CONFORMAL_POSE_CHECK_CAMERA(Camera, Scalar);
  const std::size_t n = static_cast<std::size_t>(keypoints_3d.size());
  if (n == 0) detail::throw_invalid("keypoints_3d is empty");
  if (static_cast<std::size_t>(keypoints_2d_gt.size()) != n)
    detail::throw_invalid("keypoints_2d_gt size does not match keypoints_3d", keypoints_2d_gt.size());
  if (!detail::all_finite(pose.R) || !detail::all_finite(pose.t)) detail::throw_invalid("pose is not finite");
  using std::sqrt;
  Scalar sum(0);
  for (std::size_t i = 0; i < n; ++i) {
    const Eigen::Matrix<Scalar, 3, 1> p_cam = pose.R * keypoints_3d[i] + pose.t;
    if (!(p_cam(2) > Scalar(0))) return std::numeric_limits<Scalar>::infinity();
    const Eigen::Matrix<Scalar, 2, 1> r = camera(p_cam) - keypoints_2d_gt[i];
    sum += sqrt(r.squaredNorm());
  }
  return sum / Scalar(n);
}

/// Acc's per-instance test: error strictly below the threshold ("below 5 px", as PVNet's
/// `proj_mean_diff < threshold`). An error exactly at the threshold is not accurate.
/// @param mean_error_px mean reprojection error (mean_reprojection_error_px()), px; >= 0, +inf allowed.
/// @param threshold_px Acc threshold, px; positive and finite (default kAccuracyThresholdPx = 5).
/// @return mean_error_px < threshold_px.
/// @throws conformal_pose::invalid_argument for a NaN or negative error or a bad threshold.
inline bool accurate(double mean_error_px, double threshold_px = kAccuracyThresholdPx) {
  if (std::isnan(mean_error_px) || mean_error_px < 0.0)
    detail::throw_invalid("mean_error_px must be >= 0 (infinity allowed)", mean_error_px);
  if (!(threshold_px > 0.0) || !std::isfinite(threshold_px))
    detail::throw_invalid("threshold_px must be positive and finite", threshold_px);
  return mean_error_px < threshold_px;
}

// ---------------------------------------------------------------------------------------------
// Keypoint regions (paper eq. kpt_cover and "2D keypoint confidence region radius").

/// eta_kpt's per-instance event: every ground-truth keypoint inside its region.
/// @param regions calibrated regions, one per keypoint.
/// @param keypoints_gt ground-truth keypoints, px; same count and order (indexable, size()).
/// @return true when every keypoint lies in its region (all_contained()).
/// @throws conformal_pose::invalid_argument when the counts differ.
template <class Scalar, class Points>
bool keypoints_covered(const KeypointRegions<Scalar>& regions, const Points& keypoints_gt) {
  return all_contained(regions, keypoints_gt);
}

/// Mean over keypoints of the region radius, pixels. A ball contributes its radius (the paper's
/// sqrt(det Sigma) q); an ellipse its equal-area radius det(S)^(1/4), so that Mahalanobis ellipses and
/// balls are compared by area. +infinity when some region is unbounded (infinite conformal quantile).
/// @param regions one region per keypoint; not empty.
/// @return mean equivalent radius, px (+inf as above).
/// @throws conformal_pose::invalid_argument for an empty `regions`.
template <class Scalar>
Scalar mean_region_radius_px(const KeypointRegions<Scalar>& regions) {
  if (regions.empty()) detail::throw_invalid("regions is empty");
  Scalar sum(0);
  for (const KeypointRegion<Scalar>& r : regions) sum += r.equivalent_radius();
  return sum / Scalar(regions.size());
}

// ---------------------------------------------------------------------------------------------
// Pose regions: the volume threshold (paper sec. 4.2, "6D pose confidence region volume").

/// tau_R = 90^3 deg^3, the default rotation volume threshold (paper sec. 4.2).
inline constexpr double kTauRotationDeg3 = 90.0 * 90.0 * 90.0;
/// tau_t = 1 m^3, the default translation volume threshold (paper sec. 4.2).
inline constexpr double kTauTranslationM3 = 1.0;

/// The volume thresholds tau above which a pose region counts as Out (uninformative).
struct VolumeThresholds {
  double rotation_deg3 = kTauRotationDeg3;    ///< tau_R, deg^3; positive, finite
  double translation_m3 = kTauTranslationM3;  ///< tau_t, m^3; positive, finite
};

/// "Out": the region's volume exceeds tau. Exactly tau is in bounds. +infinity (a region that is the
/// whole space, or a failed one) is Out. Throws on NaN or a negative volume.
/// @param volume region volume (deg^3 or m^3, as tau); >= 0, +inf allowed.
/// @param tau threshold in the same unit; positive and finite.
/// @return volume > tau.
/// @throws conformal_pose::invalid_argument for a NaN or negative volume or a bad tau.
inline bool volume_out(double volume, double tau) {
  if (std::isnan(volume) || volume < 0.0)
    detail::throw_invalid("region volume must be >= 0 (infinity allowed)", volume);
  if (!(tau > 0.0) || !std::isfinite(tau))
    detail::throw_invalid("volume threshold tau must be positive and finite", tau);
  return volume > tau;
}

/// The paper's coverage rule: the truth is inside the region AND the region is not Out
/// ("when calculating pose coverage, it is regarded as a failure to cover the true pose").
/// @param truth_inside the true rotation (or translation) lies in the region.
/// @param volume region volume (deg^3 or m^3); >= 0, +inf allowed.
/// @param tau threshold in the same unit; positive and finite.
/// @return truth_inside && !volume_out(volume, tau).
/// @throws conformal_pose::invalid_argument as volume_out().
inline bool pose_region_covers(bool truth_inside, double volume, double tau) {
  return !volume_out(volume, tau) && truth_inside;
}

// ---------------------------------------------------------------------------------------------
// Accumulation over the test instances of one method (and one object).

/// One test instance as one method saw it.
struct InstanceRecord {
  bool accurate = false;            ///< `accurate(mean_reprojection_error_px(...))` of the method's pose
  bool kpt_covered = false;         ///< `keypoints_covered(regions, keypoints_gt)`
  double mean_radius_px = 0.0;      ///< `mean_region_radius_px(regions)`; +inf allowed
  bool rot_inside = false;          ///< true rotation (Euler ZYX difference) inside the rotation region
  double rot_volume = 0.0;          ///< rotation region volume, deg^3; +inf allowed (Out)
  bool trans_inside = false;        ///< true translation inside the translation region
  double trans_volume = 0.0;        ///< translation region volume, m^3; +inf allowed (Out)
  bool rot_inside_tangent = false;  ///< true rotation inside the region in the tangent chart, Log(R_gt R_hat^T)
  /// Volume of the tangent-chart region, deg^3, when the method has one of its own; when absent the
  /// Out rule of eta_R_tangent uses `rot_volume`.
  std::optional<double> rot_volume_tangent;
  /// The whole pose inside the method's pose region (a joint 6-D region tests that itself); when
  /// absent, eta_pose uses rot_inside_tangent && trans_inside (the two blocks as a product).
  std::optional<bool> pose_inside;
  double microseconds = 0.0;  ///< time the method spent on this instance
};

/// The figures of docs/design.md 3 / results.json for one method. Shares in [0, 1].
/// JSON keys: the member names, except V_t_1em3m3 which is "V_t_1e-3m3".
struct MethodSummary {
  double acc = 0.0;             ///< Acc: share of instances with InstanceRecord::accurate
  double eta_kpt = 0.0;         ///< share with every keypoint inside its region
  double mean_radius_px = 0.0;  ///< mean over instances of InstanceRecord::mean_radius_px, px; +inf if one is
  double eta_R = 0.0;           ///< share with the true rotation inside (Euler ZYX) and the rotation region not Out
  double eta_t = 0.0;           ///< share with the true translation inside and the translation region not Out
  /// eta_R in the tangent chart: rot_inside_tangent and not Out (by rot_volume_tangent if given).
  double eta_R_tangent = 0.0;
  /// Share with the whole pose covered (rotation in the tangent chart) and neither block Out.
  double eta_pose = 0.0;
  std::optional<double> V_R_1e3deg3;  ///< mean in-tau rotation volume / 1e3; absent when every region is Out
  std::optional<double> V_t_1em3m3;   ///< mean in-tau translation volume / 1e-3; absent when every region is Out
  std::size_t out_R = 0;          ///< instances whose rotation region is Out (volume > tau_R)
  std::size_t out_t = 0;          ///< instances whose translation region is Out (volume > tau_t)
  std::size_t instances = 0;      ///< test instances summarised
  double us_per_instance = 0.0;   ///< mean time per instance, microseconds
};

/// Accumulates InstanceRecords and produces a MethodSummary (paper sec. 4.2 definitions).
class MethodMetrics {
 public:
  /// @param tau volume thresholds for the Out rule (default: the paper's 90^3 deg^3, 1 m^3).
  /// @throws conformal_pose::invalid_argument unless both thresholds are positive and finite.
  explicit MethodMetrics(VolumeThresholds tau = VolumeThresholds{}) : tau_(tau) {
    if (!(tau.rotation_deg3 > 0.0) || !std::isfinite(tau.rotation_deg3))
      detail::throw_invalid("tau.rotation_deg3 must be positive and finite", tau.rotation_deg3);
    if (!(tau.translation_m3 > 0.0) || !std::isfinite(tau.translation_m3))
      detail::throw_invalid("tau.translation_m3 must be positive and finite", tau.translation_m3);
  }

  /// Records one test instance.
  /// Throws invalid_argument (naming the field) on a NaN or negative number; nothing is recorded then.
  /// @param r the instance; mean_radius_px and volumes >= 0 (+inf allowed), microseconds finite >= 0.
  /// @throws conformal_pose::invalid_argument as above.
  void add(const InstanceRecord& r) {
    if (std::isnan(r.mean_radius_px) || r.mean_radius_px < 0.0)
      detail::throw_invalid("InstanceRecord.mean_radius_px must be >= 0", r.mean_radius_px);
    if (!std::isfinite(r.microseconds) || r.microseconds < 0.0)
      detail::throw_invalid("InstanceRecord.microseconds must be finite and >= 0", r.microseconds);
    const bool out_r = checked_out(r.rot_volume, tau_.rotation_deg3, "InstanceRecord.rot_volume");
    const bool out_t = checked_out(r.trans_volume, tau_.translation_m3, "InstanceRecord.trans_volume");
    const bool out_r_tangent = r.rot_volume_tangent ? checked_out(*r.rot_volume_tangent, tau_.rotation_deg3,
                                                                  "InstanceRecord.rot_volume_tangent")
                                                    : out_r;
    ++instances_;
    accurate_ += r.accurate ? 1 : 0;
    kpt_covered_ += r.kpt_covered ? 1 : 0;
    radius_sum_ += r.mean_radius_px;
    rot_covered_ += (r.rot_inside && !out_r) ? 1 : 0;
    trans_covered_ += (r.trans_inside && !out_t) ? 1 : 0;
    rot_tangent_covered_ += (r.rot_inside_tangent && !out_r_tangent) ? 1 : 0;
    const bool pose_in = r.pose_inside ? *r.pose_inside : (r.rot_inside_tangent && r.trans_inside);
    pose_covered_ += (pose_in && !out_r_tangent && !out_t) ? 1 : 0;
    if (out_r) {
      ++out_R_;
    } else {
      rot_volume_sum_ += r.rot_volume;
      ++rot_in_tau_;
    }
    if (out_t) {
      ++out_t_;
    } else {
      trans_volume_sum_ += r.trans_volume;
      ++trans_in_tau_;
    }
    microseconds_sum_ += r.microseconds;
  }

  /// Pools another accumulator's instances into this one (same thresholds required).
  /// @param o accumulator with the same VolumeThresholds.
  /// @throws conformal_pose::invalid_argument when the thresholds differ (nothing is merged then).
  void merge(const MethodMetrics& o) {
    if (o.tau_.rotation_deg3 != tau_.rotation_deg3 || o.tau_.translation_m3 != tau_.translation_m3)
      detail::throw_invalid("merge: accumulators use different volume thresholds");
    instances_ += o.instances_;
    accurate_ += o.accurate_;
    kpt_covered_ += o.kpt_covered_;
    rot_covered_ += o.rot_covered_;
    trans_covered_ += o.trans_covered_;
    rot_tangent_covered_ += o.rot_tangent_covered_;
    pose_covered_ += o.pose_covered_;
    out_R_ += o.out_R_;
    out_t_ += o.out_t_;
    rot_in_tau_ += o.rot_in_tau_;
    trans_in_tau_ += o.trans_in_tau_;
    radius_sum_ += o.radius_sum_;
    rot_volume_sum_ += o.rot_volume_sum_;
    trans_volume_sum_ += o.trans_volume_sum_;
    microseconds_sum_ += o.microseconds_sum_;
  }

  /// @return number of instances added (merged ones included).
  std::size_t instances() const { return instances_; }
  /// @return the volume thresholds given at construction.
  const VolumeThresholds& thresholds() const { return tau_; }

  /// The figures over every instance added so far.
  /// Throws invalid_argument when no instance was added (every share would be 0/0).
  /// @return shares, mean radius, mean in-tau volumes, Out counts and mean time.
  /// @throws conformal_pose::invalid_argument when instances() == 0.
  MethodSummary summary() const {
    if (instances_ == 0) detail::throw_invalid("MethodMetrics::summary: no instance recorded");
    const double n = static_cast<double>(instances_);
    MethodSummary s;
    s.acc = static_cast<double>(accurate_) / n;
    s.eta_kpt = static_cast<double>(kpt_covered_) / n;
    s.mean_radius_px = radius_sum_ / n;
    s.eta_R = static_cast<double>(rot_covered_) / n;
    s.eta_t = static_cast<double>(trans_covered_) / n;
    s.eta_R_tangent = static_cast<double>(rot_tangent_covered_) / n;
    s.eta_pose = static_cast<double>(pose_covered_) / n;
    if (rot_in_tau_ > 0) s.V_R_1e3deg3 = rot_volume_sum_ / static_cast<double>(rot_in_tau_) / 1e3;
    if (trans_in_tau_ > 0) s.V_t_1em3m3 = trans_volume_sum_ / static_cast<double>(trans_in_tau_) / 1e-3;
    s.out_R = out_R_;
    s.out_t = out_t_;
    s.instances = instances_;
    s.us_per_instance = microseconds_sum_ / n;
    return s;
  }

 private:
  static bool checked_out(double volume, double tau, const char* field) {
    if (std::isnan(volume) || volume < 0.0)
      detail::throw_invalid(std::string(field) + " must be >= 0 (infinity allowed)", volume);
    return volume > tau;
  }

  VolumeThresholds tau_;
  std::size_t instances_ = 0, accurate_ = 0, kpt_covered_ = 0, rot_covered_ = 0, trans_covered_ = 0,
              rot_tangent_covered_ = 0, pose_covered_ = 0, out_R_ = 0, out_t_ = 0, rot_in_tau_ = 0, trans_in_tau_ = 0;
  double radius_sum_ = 0.0, rot_volume_sum_ = 0.0, trans_volume_sum_ = 0.0, microseconds_sum_ = 0.0;
};

/// The paper's "mean" row over objects: the unweighted mean of the per-object shares, radii and
/// volumes (a volume over the objects where it is present; absent when absent for all), the sums of
/// the Out counts and instances, and the instance-weighted time per instance.
/// Pooling instances instead is MethodMetrics::merge.
/// @param per_object one summary per object; none with instances == 0.
/// @return the mean row.
/// @throws conformal_pose::invalid_argument for an empty list or a summary with no instances.
inline MethodSummary mean_over_objects(const std::vector<MethodSummary>& per_object) {
  if (per_object.empty()) detail::throw_invalid("mean_over_objects: no summary given");
  MethodSummary m;
  double vr = 0.0, vt = 0.0, us = 0.0;
  std::size_t nvr = 0, nvt = 0;
  for (const MethodSummary& s : per_object) {
    if (s.instances == 0) detail::throw_invalid("mean_over_objects: a summary has no instances");
    m.acc += s.acc;
    m.eta_kpt += s.eta_kpt;
    m.mean_radius_px += s.mean_radius_px;
    m.eta_R += s.eta_R;
    m.eta_t += s.eta_t;
    m.eta_R_tangent += s.eta_R_tangent;
    m.eta_pose += s.eta_pose;
    if (s.V_R_1e3deg3) {
      vr += *s.V_R_1e3deg3;
      ++nvr;
    }
    if (s.V_t_1em3m3) {
      vt += *s.V_t_1em3m3;
      ++nvt;
    }
    m.out_R += s.out_R;
    m.out_t += s.out_t;
    m.instances += s.instances;
    us += s.us_per_instance * static_cast<double>(s.instances);
  }
  const double k = static_cast<double>(per_object.size());
  m.acc /= k;
  m.eta_kpt /= k;
  m.mean_radius_px /= k;
  m.eta_R /= k;
  m.eta_t /= k;
  m.eta_R_tangent /= k;
  m.eta_pose /= k;
  if (nvr > 0) m.V_R_1e3deg3 = vr / static_cast<double>(nvr);
  if (nvt > 0) m.V_t_1em3m3 = vt / static_cast<double>(nvt);
  m.us_per_instance = us / static_cast<double>(m.instances);
  return m;
}

// ---------------------------------------------------------------------------------------------
// Binomial helpers: is an observed coverage k/n consistent with a target 1 - eps?

namespace detail {

/// Continued fraction of I_x(a, b) (DLMF 8.17.22), evaluated by the modified Lentz method
/// (Lentz 1976; Thompson & Barnett 1986). Converges fast for x < (a + 1) / (a + b + 2).
///   I_x(a,b) = x^a (1-x)^b / (a B(a,b)) * 1 / (1 + d_1 / (1 + d_2 / (1 + ...)))
///   d_2m   =  m (b - m) x / ((a + 2m - 1)(a + 2m)),
///   d_2m+1 = -(a + m)(a + b + m) x / ((a + 2m)(a + 2m + 1)).
inline double incomplete_beta_continued_fraction(double a, double b, double x) {
  const double tiny = 1e-300, eps = 1e-16;
  // f = b0 + a1/(b1 + a2/(b2 + ...)) with b0 = 0, a1 = 1, a_{j+1} = d_j, b_j = 1.
  double f = tiny, C = tiny, D = 0.0;
  for (int j = 1; j <= 10000; ++j) {
    double aj;
    if (j == 1) {
      aj = 1.0;
    } else {
      const int i = j - 1;  // d_i
      const double m = static_cast<double>(i / 2);
      aj = (i % 2 == 0) ? m * (b - m) * x / ((a + 2.0 * m - 1.0) * (a + 2.0 * m))
                        : -(a + m) * (a + b + m) * x / ((a + 2.0 * m) * (a + 2.0 * m + 1.0));
    }
    D = 1.0 + aj * D;
    if (std::fabs(D) < tiny) D = tiny;
    C = 1.0 + aj / C;
    if (std::fabs(C) < tiny) C = tiny;
    D = 1.0 / D;
    const double delta = C * D;
    f *= delta;
    if (std::fabs(delta - 1.0) < eps) return f;
  }
  return f;  // not reached for the a, b, x of binomial problems up to n ~ 1e7
}

}  // namespace detail

/// Regularized incomplete beta I_x(a, b) = B(x; a, b) / B(a, b), a, b > 0, x in [0, 1].
/// @param a first shape parameter; positive and finite.
/// @param b second shape parameter; positive and finite.
/// @param x argument in [0, 1].
/// @return I_x(a, b) in [0, 1] (exactly 0 at x = 0, 1 at x = 1).
/// @throws conformal_pose::invalid_argument for a or b not positive and finite, or x outside [0, 1].
inline double regularized_incomplete_beta(double a, double b, double x) {
  if (!(a > 0.0) || !std::isfinite(a)) detail::throw_invalid("incomplete beta: a must be positive", a);
  if (!(b > 0.0) || !std::isfinite(b)) detail::throw_invalid("incomplete beta: b must be positive", b);
  if (!(x >= 0.0 && x <= 1.0)) detail::throw_invalid("incomplete beta: x must be in [0, 1]", x);
  if (x == 0.0) return 0.0;
  if (x == 1.0) return 1.0;
  const double log_front =
      a * std::log(x) + b * std::log1p(-x) - (std::lgamma(a) + std::lgamma(b) - std::lgamma(a + b));
  // Symmetry I_x(a,b) = 1 - I_{1-x}(b,a) keeps the fraction in its fast-converging range.
  if (x < (a + 1.0) / (a + b + 2.0))
    return std::exp(log_front) * detail::incomplete_beta_continued_fraction(a, b, x) / a;
  return 1.0 - std::exp(log_front) * detail::incomplete_beta_continued_fraction(b, a, 1.0 - x) / b;
}

/// P(X <= k) for X ~ Binomial(n, p) = I_{1-p}(n - k, k + 1).
/// @param k number of successes.
/// @param n number of trials.
/// @param p success probability in [0, 1].
/// @return P(X <= k); 1 when k >= n.
/// @throws conformal_pose::invalid_argument for p outside [0, 1] (checked first, also when k >= n).
inline double binomial_cdf(std::size_t k, std::size_t n, double p) {
  if (!(p >= 0.0 && p <= 1.0)) detail::throw_invalid("binomial_cdf: p must be in [0, 1]", p);
  if (k >= n) return 1.0;
  return regularized_incomplete_beta(static_cast<double>(n - k), static_cast<double>(k) + 1.0, 1.0 - p);
}

/// A closed confidence interval [lower, upper] for a success probability (binomial_interval()).
struct BinomialInterval {
  double lower = 0.0;  ///< lower end, in [0, 1]
  double upper = 1.0;  ///< upper end, in [lower, 1]
  /// @param p probability to test, e.g. the target coverage 1 - eps.
  /// @return lower <= p <= upper.
  bool contains(double p) const { return lower <= p && p <= upper; }
};

/// Clopper-Pearson ("exact") two-sided interval for a success probability from `successes` out of
/// `n` (Clopper & Pearson 1934): lower = Beta^-1(alpha/2; k, n-k+1), upper = Beta^-1(1-alpha/2; k+1, n-k),
/// alpha = 1 - confidence, with lower = 0 at k = 0 and upper = 1 at k = n. Chosen over Wilson because
/// its coverage is never below `confidence`, so a test that uses it fails only when it should.
/// The beta quantiles are found by bisection on I_x (monotone in x) to double precision.
/// @param successes observed successes k, <= n (e.g. instances covered).
/// @param n number of trials, > 0.
/// @param confidence two-sided confidence level in (0, 1), default 0.95.
/// @return [lower, upper].
/// @throws conformal_pose::invalid_argument for n = 0, successes > n or confidence outside (0, 1).
inline BinomialInterval binomial_interval(std::size_t successes, std::size_t n, double confidence = 0.95) {
  if (n == 0) detail::throw_invalid("binomial_interval: n must be positive");
  if (successes > n) detail::throw_invalid("binomial_interval: successes must be <= n", successes);
  if (!(confidence > 0.0 && confidence < 1.0))
    detail::throw_invalid("binomial_interval: confidence must be in (0, 1)", confidence);
  const double alpha = 1.0 - confidence;
  const auto beta_quantile = [](double target, double a, double b) {
    double lo = 0.0, hi = 1.0;
    for (int it = 0; it < 200; ++it) {
      const double mid = 0.5 * (lo + hi);
      if (mid <= lo || mid >= hi) break;
      if (regularized_incomplete_beta(a, b, mid) < target)
        lo = mid;
      else
        hi = mid;
    }
    return 0.5 * (lo + hi);
  };
  const double k = static_cast<double>(successes), nn = static_cast<double>(n);
  BinomialInterval ci;
  ci.lower = successes == 0 ? 0.0 : beta_quantile(0.5 * alpha, k, nn - k + 1.0);
  ci.upper = successes == n ? 1.0 : beta_quantile(1.0 - 0.5 * alpha, k + 1.0, nn - k);
  return ci;
}

}  // namespace conformal_pose
