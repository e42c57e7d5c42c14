/// @file
/// The paper's evaluation (docs/design.md 2.10 and 3): every method on the same test instances of each replica split.
///
/// Not part of the library: the `evaluate` subcommand and tests/test_evaluation.cpp include it. It
/// glues the library's pieces together exactly as a user would, so that the tables measure the
/// library and not a private variant of it.
///
/// Methods (names are the JSON keys of results.json):
///  - paper-unit: PaperDetScore balls (exact conformal quantile, radius capped at the image diagonal as
///    the paper does), weighted Huber PnP + IFT, Unit rule (c = 1). The paper's method; under the
///    default SymmetryHandling::ExceptPaper evaluated as the paper does, without symmetry handling.
///  - ours-linearized: MahalanobisScore ellipses, outer ellipsoid of the linearised image (Linearized).
///  - ours-pose-conformal: MahalanobisScore ellipses, PoseConformal scales calibrated on the same
///    calibration split (one scale per chart: Euler ZYX for eta_R, tangent for eta_R_tangent; the
///    translation scale is the same in both).
///  - ours-joint: MahalanobisScore ellipses, Joint rule (docs/design.md 9): the 6-D ellipsoid of the full
///    Sigma_y with blocks pre-weighted on the first half of the calibration split and the joint
///    quantile on the other half (calibrate_joint_scale, one per chart like pose-conformal). eta_R,
///    eta_t and the volumes are its block shadows; eta_pose tests the 6-D ellipsoid (tangent chart).
///  - ours-joint-product: MahalanobisScore ellipses, JointProduct rule: both block ellipsoids at the
///    scales of one quantile of max(s_R / m_R, s_t / m_t) (calibrate_joint_product_scales).
///  - ransag-5000: RANSAG (Yang & Pavone 2023) over the paper-unit balls; regions = convex hulls of the
///    kept samples in unwrapped Euler ZYX (deg^3), tangent coordinates about the average (deg^3, for
///    eta_R_tangent) and translation (m^3). Fewer than 4 kept samples: no hull, the region is Out.
///  - monte-carlo-1000: draws from the predicted Gaussians N(mu_n, Sigma_n) (not from the conformal
///    regions), the same weighted Huber PnP re-solved from the deterministic estimate, sample
///    covariance ellipsoids at scale 1. Like the paper's Unit rule this is a first-order error
///    ellipsoid, not a coverage claim; its keypoint "regions" are the 1-sigma ellipses it samples from.
///
/// eta_pose (every method): the true rotation (tangent chart) AND translation in the regions, neither
/// Out; for the product-form methods that is both blocks, for ours-joint the 6-D ellipsoid.
///
/// Every instance of every method is seeded from (seed, method, split, image), so results do not
/// depend on the number of threads or their scheduling.
///
/// Timing (us_per_instance): std::chrono::steady_clock around each method's per-instance work: the
/// keypoint regions plus the pose region (RANSAG: sampling plus its Euler and translation hulls;
/// Monte-Carlo: nominal PnP plus the re-solves). The second rotation region built only to measure
/// eta_R_tangent is not timed.
#pragma once

#include <algorithm>
#include <array>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <exception>
#include <functional>
#include <limits>
#include <mutex>
#include <optional>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <Eigen/Core>

#include "conformal_pose/calibration/keypoint_calibrator.hpp"
#include "conformal_pose/evaluation/replica.hpp"
#include "conformal_pose/metrics/metrics.hpp"
#include "conformal_pose/pipeline/pose_calibration.hpp"
#include "conformal_pose/pipeline/pose_estimator.hpp"
#include "conformal_pose/propagation/pose_region.hpp"
#include "conformal_pose/rotation/euler_zyx.hpp"
#include "conformal_pose/rotation/parameterization.hpp"
#include "conformal_pose/rotation/so3.hpp"
#include "conformal_pose/scores/nonconformity_scores.hpp"

#ifdef CONFORMAL_POSE_HAVE_BASELINES
#include "conformal_pose/baselines/convex_hull.hpp"
#include "conformal_pose/baselines/monte_carlo.hpp"
#include "conformal_pose/baselines/ransag.hpp"
#endif

namespace cp_eval {

namespace cp = conformal_pose;
namespace ev = conformal_pose::evaluation;

enum class Method : int { PaperUnit = 0, OursLinearized, OursPoseConformal, Ransag, MonteCarlo, OursJoint, OursJointProduct };
inline constexpr std::size_t kMethodCount = 7;

inline const char* method_name(Method m) {
  switch (m) {
    case Method::PaperUnit: return "paper-unit";
    case Method::OursLinearized: return "ours-linearized";
    case Method::OursPoseConformal: return "ours-pose-conformal";
    case Method::Ransag: return "ransag-5000";
    case Method::MonteCarlo: return "monte-carlo-1000";
    case Method::OursJoint: return "ours-joint";
    case Method::OursJointProduct: return "ours-joint-product";
  }
  return "unknown";
}

inline const std::vector<Method>& all_methods() {
  static const std::vector<Method> m{Method::PaperUnit,  Method::OursLinearized,   Method::OursPoseConformal,
                                     Method::OursJoint,  Method::OursJointProduct, Method::Ransag,
                                     Method::MonteCarlo};
  return m;
}

inline std::optional<Method> method_from_name(const std::string& name) {
  for (Method m : all_methods())
    if (name == method_name(m)) return m;
  return std::nullopt;
}

/// Whether the build has the sampling baselines (qhull).
inline constexpr bool have_baselines() {
#ifdef CONFORMAL_POSE_HAVE_BASELINES
  return true;
#else
  return false;
#endif
}

/// Which methods take the nearest symmetric equivalent of the truth (rotation/symmetry.hpp) on a
/// split with symmetries.
enum class SymmetryHandling : int {
  /// Every method but paper-unit, which is evaluated as the paper evaluates it, against the annotated
  /// pose alone, so that its figures compare with the paper's tables.
  ExceptPaper = 0,
  On,   ///< every method
  Off   ///< none: the annotated pose alone, as the paper and the sampling baseline do
};

/// The CLI's and the report's names of the modes.
inline const char* symmetry_handling_name(SymmetryHandling h) {
  switch (h) {
    case SymmetryHandling::ExceptPaper: return "except-paper";
    case SymmetryHandling::On: return "on";
    case SymmetryHandling::Off: return "off";
  }
  return "unknown";
}

/// Every mode, the default first.
inline constexpr SymmetryHandling kSymmetryHandlings[] = {SymmetryHandling::ExceptPaper, SymmetryHandling::On,
                                                          SymmetryHandling::Off};

inline std::optional<SymmetryHandling> symmetry_handling_from_name(const std::string& name) {
  for (SymmetryHandling h : kSymmetryHandlings)
    if (name == symmetry_handling_name(h)) return h;
  return std::nullopt;
}

/// Whether method `m` takes the nearest symmetric equivalent under `h`.
inline bool uses_symmetry(Method m, SymmetryHandling h) {
  return h == SymmetryHandling::On || (h == SymmetryHandling::ExceptPaper && m != Method::PaperUnit);
}

struct EvaluationOptions {
  double epsilon = 0.1;
  /// Seed of the methods' own randomness (RANSAG, Monte-Carlo); the replica has its own.
  std::uint64_t seed = 1;
  std::vector<Method> methods = all_methods();
  /// The method names say 5000 / 1000; tests lower these to stay fast under sanitizers.
  std::size_t ransag_trials = 5000;
  std::size_t monte_carlo_draws = 1000;
  double huber_delta = 1.345;
  /// Symmetry handling (rotation/symmetry.hpp): for a split with symmetries, a method that uses it
  /// takes the nearest equivalent T_gt * S of the truth in every score, coverage event and accuracy.
  SymmetryHandling symmetry = SymmetryHandling::ExceptPaper;
  unsigned threads = 2;
  /// Called (serialised) with one line per finished split x method; may be empty.
  std::function<void(const std::string&)> progress;
};

/// One method on one split.
struct MethodSplitResult {
  bool ran = false;
  cp::MethodMetrics metrics = cp::MethodMetrics(cp::VolumeThresholds{});
  /// Instances on which the method produced no pose or no region at all (counted as Out, not accurate).
  std::size_t failures = 0;
  /// Per test instance, in order: region volumes (deg^3 Euler ZYX, m^3); +inf where no region.
  std::vector<double> rotation_volume_deg3, translation_volume_m3;
  double seconds = 0.0;
};

/// The keypoint quantiles of one calibration split under one symmetry handling.
struct KeypointCalibration {
  cp::ConformalQuantile<double> paper_det;    ///< PaperDetScore quantile (paper-unit, RANSAG)
  cp::ConformalQuantile<double> mahalanobis;  ///< MahalanobisScore quantile (ours-*)
};

/// What the calibration split gave.
struct SplitCalibration {
  /// The keypoint quantiles with and without symmetry handling, each when a selected method needs
  /// it (on a split without symmetries the two are the same).
  std::optional<KeypointCalibration> with_symmetry, without_symmetry;
  /// When ours-pose-conformal, ours-joint or ours-joint-product runs (the joint scales are inside),
  /// with those methods' symmetry handling.
  std::optional<cp::PoseScaleCalibration> pose_euler, pose_tangent;

  /// The keypoint quantiles a method uses: with or without symmetry handling.
  const KeypointCalibration& keypoints(bool symmetric) const {
    const std::optional<KeypointCalibration>& k = symmetric ? with_symmetry : without_symmetry;
    if (!k)
      throw cp::invalid_argument(std::string("the split's keypoint calibration ") +
                                 (symmetric ? "with" : "without") + " symmetry handling did not run");
    return *k;
  }
};

struct SplitResult {
  std::string name;
  std::size_t calibration_images = 0, test_images = 0;
  /// Size of the split's symmetry group (1: the object has none), which the methods that use
  /// symmetry handling apply.
  std::size_t symmetries = 1;
  SplitCalibration calibration;
  std::array<MethodSplitResult, kMethodCount> methods;
};

struct EvaluationResult {
  std::string dataset;  ///< "lmo" or "speed" (replicas), or the BOP dataset's folder name
  double epsilon = 0.1;
  std::uint64_t seed = 0;
  /// Whether the predictions were simulated (then `detector` is the model); false for real data,
  /// described by `source`.
  bool simulated = true;
  std::string source;
  SymmetryHandling symmetry = SymmetryHandling::ExceptPaper;  ///< EvaluationOptions::symmetry
  ev::DetectorModel detector;
  std::vector<Method> methods;
  std::vector<SplitResult> splits;
  double seconds = 0.0;

  const MethodSplitResult& at(std::size_t split, Method m) const { return splits.at(split).methods[std::size_t(m)]; }
  cp::MethodSummary summary(std::size_t split, Method m) const { return at(split, m).metrics.summary(); }
  /// The paper's mean row: unweighted mean over splits (objects or folds).
  cp::MethodSummary mean(Method m) const {
    std::vector<cp::MethodSummary> s;
    for (std::size_t i = 0; i < splits.size(); ++i) s.push_back(summary(i, m));
    return cp::mean_over_objects(s);
  }
};

/// `r` on the splits `split_index` (in that order) and the methods `methods` alone.
inline EvaluationResult select(const EvaluationResult& r, const std::vector<std::size_t>& split_index,
                               const std::vector<Method>& methods) {
  EvaluationResult out = r;
  out.splits.clear();
  for (std::size_t i : split_index) out.splits.push_back(r.splits.at(i));
  out.methods = methods;
  return out;
}

namespace impl {

inline constexpr std::uint64_t kStreamRansag = 0x52414E534147ull;
inline constexpr std::uint64_t kStreamMonteCarlo = 0x4D43ull;

using Clock = std::chrono::steady_clock;
inline double microseconds_since(Clock::time_point t0) {
  return std::chrono::duration<double, std::micro>(Clock::now() - t0).count();
}

constexpr double kInf = std::numeric_limits<double>::infinity();

/// The symmetry group of a split with or without symmetry handling: its own, or the identity alone.
inline const cp::SymmetryGroup& symmetry_of(const ev::EvaluationSplit& split, bool symmetric) {
  static const cp::SymmetryGroup trivial;
  return symmetric ? split.symmetry : trivial;
}

/// The symmetry group method `m` uses on a split under the options.
inline const cp::SymmetryGroup& symmetry_of(const ev::EvaluationSplit& split, Method m, const EvaluationOptions& o) {
  return symmetry_of(split, uses_symmetry(m, o.symmetry));
}

/// The keypoints of the truth's other equivalents (empty for the identity alone).
inline std::vector<std::vector<Eigen::Vector2d>> equivalent_keypoints(const ev::EvaluationSplit& split,
                                                                     const ev::EvaluationInstance& im,
                                                                     const cp::SymmetryGroup& group) {
  if (group.trivial()) return {};
  return cp::equivalent_keypoints(ev::camera_of(split, im), im.keypoints_3d, im.pose_gt, group);
}

inline std::vector<cp::CalibrationInstance<double>> calibration_instances(const ev::EvaluationSplit& split,
                                                                         const cp::SymmetryGroup& group) {
  std::vector<cp::CalibrationInstance<double>> out;
  out.reserve(split.calibration.size());
  for (const auto& im : split.calibration)
    out.push_back({im.predictions, im.keypoints_2d_gt, equivalent_keypoints(split, im, group)});
  return out;
}

inline double image_diagonal_px(const ev::EvaluationSplit& s) {
  return std::sqrt(double(s.image_size(0)) * s.image_size(0) + double(s.image_size(1)) * s.image_size(1));
}

/// Keypoint regions of one method; an infinite quantile gives unbounded regions (pose region Out).
template <class Score>
cp::KeypointRegions<double> keypoint_regions(const cp::KeypointPrediction<double>& p, double q,
                                            const cp::RegionOptions& options = {}) {
  return cp::KeypointCalibrator<Score>::regions(p, q, options);
}

using Estimator = cp::PinholePoseEstimator<cp::HuberLoss>;

inline Estimator make_estimator(const cp::PinholeCamera<double>& camera, const std::vector<Eigen::Vector3d>& points,
                                const EvaluationOptions& o) {
  return Estimator(cp::PinholeObjective<cp::HuberLoss>(camera, points, cp::HuberLoss(o.huber_delta)),
                   cp::EpnpInitializer(camera, points));
}

/// The split's estimator, reused across instances, and one for an instance with its own camera
/// (BOP: cam_K per image), rebuilt only when that camera differs from the previous one's (a BOP
/// split usually has one K throughout).
class Estimators {
 public:
  Estimators(const ev::EvaluationSplit& split, const ev::EvaluationInstance& any, const EvaluationOptions& o)
      : options_(o), shared_(make_estimator(split.camera, any.keypoints_3d, o)) {}
  Estimator& operator()(const ev::EvaluationInstance& im) {
    if (!im.camera) return shared_;
    if (!own_ || !(own_camera_.K() == im.camera->K())) {
      own_.emplace(make_estimator(*im.camera, im.keypoints_3d, options_));
      own_camera_ = *im.camera;
    }
    return *own_;
  }

 private:
  const EvaluationOptions& options_;
  Estimator shared_;
  std::optional<Estimator> own_;
  cp::PinholeCamera<double> own_camera_;
};

/// The deterministic pipeline's outcome in both charts, from one solve: a failed stage (this call's,
/// never a previous image's) leaves pose_ok false and the image counts as a failure.
struct DeterministicOutcome {
  bool pose_ok = false;
  cp::Pose<double> pose;
  bool euler_ok = false, tangent_ok = false;
  cp::PoseRegion<cp::EulerZYX> euler;
  cp::PoseRegion<cp::Tangent> tangent;
};

inline DeterministicOutcome deterministic_outcome(const cp::PoseSolution& s, cp::PoseRegion<cp::EulerZYX> euler,
                                                  const cp::KeypointRegions<double>& regions,
                                                  const cp::PoseRegionOptions& tangent_options) {
  DeterministicOutcome o;
  o.pose_ok = s.ok();
  if (!o.pose_ok) return o;
  o.pose = s.pose();
  o.euler = std::move(euler);
  o.euler_ok = o.euler.formed();
  o.tangent = cp::make_pose_region<cp::Tangent>(s, regions, tangent_options);
  o.tangent_ok = o.tangent.formed();
  return o;
}

/// Acc of a pose: its mean reprojection error against the nearest equivalent's keypoints < 5 px.
inline bool accurate_pose(const ev::EvaluationSplit& split, const ev::EvaluationInstance& im, const cp::Pose<double>& pose,
                          const std::vector<std::vector<Eigen::Vector2d>>& equivalents) {
  const cp::PinholeCamera<double>& camera = ev::camera_of(split, im);
  double e = cp::mean_reprojection_error_px(camera, pose, im.keypoints_3d, im.keypoints_2d_gt);
  for (const auto& x : equivalents) e = std::min(e, cp::mean_reprojection_error_px(camera, pose, im.keypoints_3d, x));
  return cp::accurate(e);
}

/// Fills the pose part of a record from a deterministic outcome; volumes +inf where no region.
/// Coverage is of the nearest equivalent in `group` (the identity alone: the truth itself).
inline void record_pose(const DeterministicOutcome& o, const ev::EvaluationInstance& im, const ev::EvaluationSplit& split,
                        const cp::SymmetryGroup& group, const std::vector<std::vector<Eigen::Vector2d>>& equivalents,
                        cp::InstanceRecord& r) {
  r.rot_volume = r.trans_volume = kInf;
  r.rot_volume_tangent = kInf;
  if (!o.pose_ok) return;
  r.accurate = accurate_pose(split, im, o.pose, equivalents);
  if (o.euler_ok) {
    r.rot_inside = cp::covers_equivalent(o.euler, im.pose_gt, group).rotation;
    r.rot_volume = o.euler.rotation.volume();
  }
  if (o.tangent_ok) {
    const cp::EquivalentCoverage c = cp::covers_equivalent(o.tangent, im.pose_gt, group);
    r.pose_inside = c.pose;  // the 6-D ellipsoid for the Joint rule
    r.rot_inside_tangent = c.rotation;
    r.rot_volume_tangent = o.tangent.rotation.volume();
    r.trans_inside = c.translation;
    r.trans_volume = o.tangent.translation.volume();
  } else if (o.euler_ok) {
    r.trans_inside = cp::covers_equivalent(o.euler, im.pose_gt, group).translation;
    r.trans_volume = o.euler.translation.volume();
  }
}

/// Keypoint coverage: the regions hold the keypoints of the truth or of one of its equivalents.
inline void record_keypoints(const cp::KeypointRegions<double>& regions, const ev::EvaluationInstance& im,
                             const std::vector<std::vector<Eigen::Vector2d>>& equivalents, cp::InstanceRecord& r) {
  r.kpt_covered = cp::keypoints_covered(regions, im.keypoints_2d_gt);
  for (std::size_t k = 0; k < equivalents.size() && !r.kpt_covered; ++k)
    r.kpt_covered = cp::keypoints_covered(regions, equivalents[k]);
  r.mean_radius_px = cp::mean_region_radius_px(regions);
}

/// Pose-conformal scales from the calibration split: the Mahalanobis regions of each calibration
/// image, one solve, the records in both charts, and the exact quantile of the true errors.
inline void calibrate_pose(const ev::EvaluationSplit& split, const EvaluationOptions& o, SplitCalibration& c) {
  Estimators estimators(split, split.calibration.front(), o);
  const bool symmetric = uses_symmetry(Method::OursPoseConformal, o.symmetry);
  const cp::SymmetryGroup& group = symmetry_of(split, symmetric);
  const double q = c.keypoints(symmetric).mahalanobis.quantile;
  std::vector<cp::PoseCalibrationRecord> euler, tangent;
  euler.reserve(split.calibration.size());
  tangent.reserve(split.calibration.size());
  for (const auto& im : split.calibration) {
    const auto regions = keypoint_regions<cp::MahalanobisScore>(im.predictions, q);
    const cp::PoseSolution& s = estimators(im).estimate(im.predictions);
    euler.push_back(cp::pose_calibration_record<cp::EulerZYX>(s, regions, im.pose_gt, group));
    tangent.push_back(cp::pose_calibration_record<cp::Tangent>(s, regions, im.pose_gt, group));
  }
  c.pose_euler = cp::calibrate_pose_scales(euler, o.epsilon);
  c.pose_tangent = cp::calibrate_pose_scales(tangent, o.epsilon);
}

inline SplitCalibration calibrate_split(const ev::EvaluationSplit& split, const EvaluationOptions& o) {
  if (split.calibration.empty()) throw cp::invalid_argument("split " + split.name + " has no calibration images");
  SplitCalibration c;
  const auto keypoints = [&](bool symmetric) {
    const auto inst = calibration_instances(split, symmetry_of(split, symmetric));
    return KeypointCalibration{cp::KeypointCalibrator<cp::PaperDetScore>(o.epsilon).calibrate(inst),
                               cp::KeypointCalibrator<cp::MahalanobisScore>(o.epsilon).calibrate(inst)};
  };
  bool with = false, without = false;
  for (Method m : o.methods) (uses_symmetry(m, o.symmetry) ? with : without) = true;
  if (with) c.with_symmetry = keypoints(true);
  if (without) c.without_symmetry = split.symmetry.trivial() && with ? *c.with_symmetry : keypoints(false);
  for (Method m : {Method::OursPoseConformal, Method::OursJoint, Method::OursJointProduct})
    if (std::find(o.methods.begin(), o.methods.end(), m) != o.methods.end()) {
      calibrate_pose(split, o, c);
      break;
    }
  return c;
}

/// The pose region options of a deterministic method in the Euler ZYX (euler) or the tangent
/// chart, with the scales the split's calibration gave in that chart (paper-unit: the Unit rule).
inline cp::PoseRegionOptions region_options(Method m, const SplitCalibration& c, bool euler) {
  cp::PoseRegionOptions opt;
  const std::optional<cp::PoseScaleCalibration>& cal = euler ? c.pose_euler : c.pose_tangent;
  const auto need = [&]() -> const cp::PoseScaleCalibration& {
    if (!cal) throw cp::invalid_argument(std::string(method_name(m)) + ": the split's pose calibration did not run");
    return *cal;
  };
  switch (m) {
    case Method::OursLinearized: opt.rule = cp::RegionRule::Linearized; break;
    case Method::OursPoseConformal:
      opt.rule = cp::RegionRule::PoseConformal;
      opt.scales = need().scales;
      break;
    case Method::OursJoint:
      opt.rule = cp::RegionRule::Joint;
      opt.joint_scale = need().joint.parameters;
      break;
    case Method::OursJointProduct:
      opt.rule = cp::RegionRule::JointProduct;
      opt.joint_product_scales = need().joint_product.scales;
      break;
    default: break;
  }
  return opt;
}

/// paper-unit, ours-linearized, ours-pose-conformal, ours-joint, ours-joint-product.
inline void run_deterministic(Method m, const ev::EvaluationSplit& split, const SplitCalibration& c,
                              const EvaluationOptions& o, MethodSplitResult& out) {
  const cp::PoseRegionOptions euler_opt = region_options(m, c, true), tangent_opt = region_options(m, c, false);
  Estimators estimators(split, split.test.front(), o);
  const cp::SymmetryGroup& group = symmetry_of(split, m, o);
  const KeypointCalibration& k = c.keypoints(uses_symmetry(m, o.symmetry));
  cp::RegionOptions paper_cap;
  paper_cap.radius_cap_px = image_diagonal_px(split);
  for (const auto& im : split.test) {
    cp::InstanceRecord r;
    Estimator& est = estimators(im);
    const auto t0 = Clock::now();
    const cp::KeypointRegions<double> regions =
        m == Method::PaperUnit ? keypoint_regions<cp::PaperDetScore>(im.predictions, k.paper_det.quantile, paper_cap)
                               : keypoint_regions<cp::MahalanobisScore>(im.predictions, k.mahalanobis.quantile);
    const cp::PoseSolution& s = est.estimate(im.predictions);
    cp::PoseRegion<cp::EulerZYX> euler = cp::make_pose_region<cp::EulerZYX>(s, regions, euler_opt);
    r.microseconds = microseconds_since(t0);
    const DeterministicOutcome d = deterministic_outcome(s, std::move(euler), regions, tangent_opt);
    const auto equivalents = equivalent_keypoints(split, im, group);
    record_keypoints(regions, im, equivalents, r);
    record_pose(d, im, split, group, equivalents, r);
    if (!d.euler_ok && !d.tangent_ok) ++out.failures;
    out.rotation_volume_deg3.push_back(r.rot_volume);
    out.translation_volume_m3.push_back(r.trans_volume);
    out.metrics.add(r);
  }
}

#ifdef CONFORMAL_POSE_HAVE_BASELINES

inline double hull_volume_or_inf(const cp::ConvexHull3& h) { return h.ok() && h.volume ? *h.volume : kInf; }

inline void run_ransag(const ev::EvaluationSplit& split, std::size_t split_index, const SplitCalibration& c,
                       const EvaluationOptions& o, MethodSplitResult& out) {
  cp::RegionOptions paper_cap;
  paper_cap.radius_cap_px = image_diagonal_px(split);
  const cp::SymmetryGroup& group = symmetry_of(split, Method::Ransag, o);
  const cp::ConformalQuantile<double>& paper_det = c.keypoints(uses_symmetry(Method::Ransag, o.symmetry)).paper_det;
  for (const auto& im : split.test) {
    const std::vector<Eigen::Vector3d>& pts = im.keypoints_3d;
    const cp::PinholeCamera<double>& camera = ev::camera_of(split, im);
    cp::InstanceRecord r;
    r.rot_volume = r.trans_volume = kInf;
    r.rot_volume_tangent = kInf;
    const auto t0 = Clock::now();
    const cp::KeypointRegions<double> regions =
        keypoint_regions<cp::PaperDetScore>(im.predictions, paper_det.quantile, paper_cap);
    std::optional<cp::RansagResult> res;
    std::optional<cp::RansagRegion> region;
    if (paper_det.finite) {
      cp::RansagOptions ro;
      ro.trials = o.ransag_trials;
      ro.seed = ev::derive_seed(o.seed, kStreamRansag, split_index, im.index);
      ro.keep_samples = true;
      res = cp::ransag(camera, pts, regions, ro);
      region = cp::ransag_region(*res);
    }
    r.microseconds = microseconds_since(t0);
    const auto equivalents = equivalent_keypoints(split, im, group);
    const std::vector<cp::Pose<double>> truths = group.equivalent_poses(im.pose_gt);
    record_keypoints(regions, im, equivalents, r);
    if (res && res->ok()) {
      r.accurate = accurate_pose(split, im, res->average, equivalents);
      for (const cp::Pose<double>& p : truths) {
        r.rot_inside = r.rot_inside || (region->rotation_hull.ok() && region->contains_rotation(p.R));
        r.trans_inside = r.trans_inside || (region->translation_hull.ok() && region->contains_translation(p.t));
      }
      r.rot_volume = hull_volume_or_inf(region->rotation_hull);
      r.trans_volume = hull_volume_or_inf(region->translation_hull);
      // Tangent chart about the average pose, Log(R_i R_avg^T) in degrees: the hull eta_R_tangent uses.
      const double k = cp::Constants<double>::deg_per_rad();
      std::vector<Eigen::Vector3d> tan;
      tan.reserve(res->samples.size());
      for (const auto& s : res->samples)
        tan.push_back(cp::so3_log(Eigen::Matrix3d(s.R * res->average.R.transpose())) * k);
      const cp::ConvexHull3 hull = cp::convex_hull(tan);
      bool pose_in = false;  // one equivalent in both blocks
      for (const cp::Pose<double>& p : truths) {
        const bool rot = hull.ok() && hull.contains(cp::so3_log(Eigen::Matrix3d(p.R * res->average.R.transpose())) * k);
        r.rot_inside_tangent = r.rot_inside_tangent || rot;
        pose_in = pose_in || (rot && region->translation_hull.ok() && region->contains_translation(p.t));
      }
      if (!group.trivial()) r.pose_inside = pose_in;
      r.rot_volume_tangent = hull_volume_or_inf(hull);
    } else {
      ++out.failures;
    }
    out.rotation_volume_deg3.push_back(r.rot_volume);
    out.translation_volume_m3.push_back(r.trans_volume);
    out.metrics.add(r);
  }
}

inline bool ellipsoid_usable(const cp::Ellipsoid3& e) { return cp::is_positive_definite(e.shape); }

inline void run_monte_carlo(const ev::EvaluationSplit& split, std::size_t split_index, const EvaluationOptions& o,
                            MethodSplitResult& out) {
  Estimators estimators(split, split.test.front(), o);
  const cp::SymmetryGroup& group = symmetry_of(split, Method::MonteCarlo, o);
  const double k = cp::Constants<double>::deg_per_rad();
  for (const auto& im : split.test) {
    const std::vector<Eigen::Vector3d>& pts = im.keypoints_3d;
    const cp::PinholeCamera<double>& camera = ev::camera_of(split, im);
    Estimator& est = estimators(im);
    cp::InstanceRecord r;
    r.rot_volume = r.trans_volume = kInf;
    r.rot_volume_tangent = kInf;
    const auto t0 = Clock::now();
    // The 1-sigma ellipses of the predicted Gaussians: what is sampled, at scale 1.
    const cp::KeypointRegions<double> regions = keypoint_regions<cp::MahalanobisScore>(im.predictions, 1.0);
    const cp::PoseSolution& nominal = est.estimate(im.predictions);
    std::optional<cp::MonteCarloResult> mc;
    if (nominal.refine.ok()) {
      cp::MonteCarloOptions mo;
      mo.draws = o.monte_carlo_draws;
      mo.seed = ev::derive_seed(o.seed, kStreamMonteCarlo, split_index, im.index);
      mc = cp::monte_carlo_pose(camera, pts, im.predictions, nominal.refine.pose, mo, cp::HuberLoss(o.huber_delta));
    }
    r.microseconds = microseconds_since(t0);
    const auto equivalents = equivalent_keypoints(split, im, group);
    record_keypoints(regions, im, equivalents, r);
    if (mc && mc->ok()) {
      const cp::Pose<double>& hat = mc->nominal;
      r.accurate = accurate_pose(split, im, hat, equivalents);
      const Eigen::Vector3d e_hat = cp::matrix_to_euler_zyx(hat.R);
      const cp::MonteCarloMoments& E = mc->euler_zyx;
      const cp::MonteCarloMoments& T = mc->tangent;
      const bool euler_usable = ellipsoid_usable(E.rotation), tangent_usable = ellipsoid_usable(T.rotation),
                 translation_usable = ellipsoid_usable(T.translation);
      bool pose_in = false;  // one equivalent in both blocks
      for (const cp::Pose<double>& p : group.equivalent_poses(im.pose_gt)) {
        const Eigen::Vector3d e_gt = e_hat + cp::euler_zyx_difference(Eigen::Vector3d(cp::matrix_to_euler_zyx(p.R)), e_hat);
        const Eigen::Vector3d w_gt = cp::so3_log(Eigen::Matrix3d(p.R * hat.R.transpose())) * k;
        const bool rot_tangent = tangent_usable && T.rotation.contains_offset(w_gt - T.rotation.center);
        const bool trans = translation_usable && T.translation.contains_offset(p.t - T.translation.center);
        r.rot_inside = r.rot_inside || (euler_usable && E.rotation.contains_offset(e_gt - E.rotation.center));
        r.rot_inside_tangent = r.rot_inside_tangent || rot_tangent;
        r.trans_inside = r.trans_inside || trans;
        pose_in = pose_in || (rot_tangent && trans);
      }
      if (!group.trivial()) r.pose_inside = pose_in;
      if (euler_usable) r.rot_volume = E.rotation.volume();
      if (tangent_usable) r.rot_volume_tangent = T.rotation.volume();
      if (translation_usable) r.trans_volume = T.translation.volume();
    } else {
      ++out.failures;
    }
    out.rotation_volume_deg3.push_back(r.rot_volume);
    out.translation_volume_m3.push_back(r.trans_volume);
    out.metrics.add(r);
  }
}

#endif  // CONFORMAL_POSE_HAVE_BASELINES

inline void run_method(Method m, const ev::EvaluationSplit& split, std::size_t split_index, const SplitCalibration& c,
                       const EvaluationOptions& o, MethodSplitResult& out) {
  out = MethodSplitResult{};
  out.rotation_volume_deg3.reserve(split.test.size());
  out.translation_volume_m3.reserve(split.test.size());
  const auto t0 = Clock::now();
  switch (m) {
    case Method::PaperUnit:
    case Method::OursLinearized:
    case Method::OursPoseConformal:
    case Method::OursJoint:
    case Method::OursJointProduct: run_deterministic(m, split, c, o, out); break;
#ifdef CONFORMAL_POSE_HAVE_BASELINES
    case Method::Ransag: run_ransag(split, split_index, c, o, out); break;
    case Method::MonteCarlo: run_monte_carlo(split, split_index, o, out); break;
#else
    case Method::Ransag:
    case Method::MonteCarlo:
      (void)split_index;
      throw cp::invalid_argument(std::string(method_name(m)) + " needs the sampling baselines (qhull), not built");
#endif
  }
  out.seconds = microseconds_since(t0) * 1e-6;
  out.ran = true;
}

/// Runs jobs 0..count-1 on up to `threads` threads; the first exception is rethrown after all joined.
inline void parallel_for(std::size_t count, unsigned threads, const std::function<void(std::size_t)>& job) {
  std::atomic<std::size_t> next{0};
  std::exception_ptr error;
  std::mutex error_mutex;
  auto worker = [&] {
    for (;;) {
      const std::size_t i = next.fetch_add(1);
      if (i >= count) return;
      try {
        job(i);
      } catch (...) {
        std::lock_guard<std::mutex> lock(error_mutex);
        if (!error) error = std::current_exception();
        next.store(count);
      }
    }
  };
  const unsigned n = static_cast<unsigned>(std::min<std::size_t>(std::max(1u, threads), std::max<std::size_t>(count, 1)));
  std::vector<std::thread> pool;
  for (unsigned t = 1; t < n; ++t) pool.emplace_back(worker);
  worker();
  for (auto& t : pool) t.join();
  if (error) std::rethrow_exception(error);
}

/// Rough relative cost, to start the long jobs first (better balance on 2 threads).
inline double method_cost(Method m) {
  switch (m) {
    case Method::MonteCarlo: return 4.0;
    case Method::Ransag: return 3.0;
    default: return 1.0;
  }
}

}  // namespace impl

/// Evaluates every selected method on every split. Throws invalid_argument on bad options or splits
/// without calibration/test images.
inline EvaluationResult evaluate(const std::string& dataset, const std::vector<ev::EvaluationSplit>& splits,
                                 const EvaluationOptions& options) {
  cp::check_epsilon(options.epsilon);
  if (splits.empty()) throw cp::invalid_argument("evaluate: no splits");
  if (options.methods.empty()) throw cp::invalid_argument("evaluate: no methods selected");
  if (options.ransag_trials == 0) throw cp::invalid_argument("evaluate: ransag_trials must be positive");
  if (options.monte_carlo_draws < 2) throw cp::invalid_argument("evaluate: monte_carlo_draws must be >= 2");
  for (const auto& s : splits)
    if (s.calibration.empty() || s.test.empty())
      throw cp::invalid_argument("evaluate: split " + s.name + " needs calibration and test images");
  const auto t0 = impl::Clock::now();
  EvaluationResult res;
  res.dataset = dataset;
  res.epsilon = options.epsilon;
  res.seed = splits.front().seed;
  res.detector = splits.front().detector;
  res.simulated = splits.front().simulated;
  res.source = splits.front().source;
  res.symmetry = options.symmetry;
  res.methods = options.methods;
  res.splits.resize(splits.size());

  std::mutex progress_mutex;
  const auto progress = [&](const std::string& line) {
    if (!options.progress) return;
    std::lock_guard<std::mutex> lock(progress_mutex);
    options.progress(line);
  };
  const auto elapsed = [&] { return impl::microseconds_since(t0) * 1e-6; };
  const auto fmt = [](double v) {
    std::ostringstream os;
    os.setf(std::ios::fixed);
    os.precision(1);
    os << v;
    return os.str();
  };

  impl::parallel_for(splits.size(), options.threads, [&](std::size_t i) {
    res.splits[i].name = splits[i].name;
    res.splits[i].calibration_images = splits[i].calibration.size();
    res.splits[i].test_images = splits[i].test.size();
    res.splits[i].symmetries = splits[i].symmetry.size();
    res.splits[i].calibration = impl::calibrate_split(splits[i], options);
  });
  progress("[" + dataset + "] calibrated " + std::to_string(splits.size()) + " splits (elapsed " + fmt(elapsed()) + " s)");

  std::vector<std::pair<std::size_t, Method>> jobs;
  for (std::size_t i = 0; i < splits.size(); ++i)
    for (Method m : options.methods) jobs.emplace_back(i, m);
  std::stable_sort(jobs.begin(), jobs.end(), [](const auto& a, const auto& b) {
    return impl::method_cost(a.second) > impl::method_cost(b.second);
  });
  impl::parallel_for(jobs.size(), options.threads, [&](std::size_t j) {
    const std::size_t i = jobs[j].first;
    const Method m = jobs[j].second;
    MethodSplitResult& out = res.splits[i].methods[std::size_t(m)];
    impl::run_method(m, splits[i], i, res.splits[i].calibration, options, out);
    progress("[" + dataset + "] " + splits[i].name + " " + method_name(m) + ": " + std::to_string(splits[i].test.size()) +
             " instances in " + fmt(out.seconds) + " s (elapsed " + fmt(elapsed()) + " s)");
  });
  res.seconds = elapsed();
  return res;
}

/// One point of the coverage-vs-eps figure: mean over splits of the cheap deterministic methods.
struct CoveragePoint {
  double epsilon = 0.0;
  cp::MethodSummary paper_unit, pose_conformal, joint;
};

/// eps = 0.05, 0.10, ..., 0.50 (paper-unit, ours-pose-conformal and ours-joint only).
inline std::vector<CoveragePoint> coverage_sweep(const std::string& dataset, const std::vector<ev::EvaluationSplit>& splits,
                                                 const EvaluationOptions& base) {
  std::vector<CoveragePoint> out;
  for (int k = 1; k <= 10; ++k) {
    EvaluationOptions o = base;
    o.epsilon = 0.05 * k;
    o.methods = {Method::PaperUnit, Method::OursPoseConformal, Method::OursJoint};
    auto user_progress = base.progress;
    o.progress = nullptr;
    const EvaluationResult r = evaluate(dataset, splits, o);
    CoveragePoint p;
    p.epsilon = o.epsilon;
    p.paper_unit = r.mean(Method::PaperUnit);
    p.pose_conformal = r.mean(Method::OursPoseConformal);
    p.joint = r.mean(Method::OursJoint);
    out.push_back(p);
    if (user_progress) {
      std::ostringstream os;
      os.precision(2);
      os << "[" << dataset << "] coverage sweep eps = " << o.epsilon << " done (" << r.seconds << " s)";
      user_progress(os.str());
    }
  }
  return out;
}

}  // namespace cp_eval
