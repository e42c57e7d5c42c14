/// @file
/// Batch estimation: B independent instances on a std::thread pool (docs/design.md 7), one status per
/// item, results bit-identical for any thread count.
///
/// Why the results cannot depend on the thread count: every item is a pure function of its own input
/// and of the estimator's configuration. Each worker thread owns a copy of the prototype estimator
/// (an estimator is not thread-safe: it holds the observations and the LM workspace), every call
/// resets the whole solution (pipeline/pose_estimator.hpp), and nothing is reduced across items, so
/// the order in which threads pick items changes no floating-point operation.
///
/// Failure policy:
///  - a numerical failure of one item (EPnP, LM, IFT, region) is that item's status; the others are
///    unaffected and the call returns normally;
///  - an exception thrown while item i is being solved (not expected: inputs are validated) is caught
///    and reported as status Error with its message, never propagated;
///  - bad input (NaN, non-SPD covariance, a radius <= 0, a ground-truth R that is not a rotation) is
///    misuse: the call throws conformal_pose::invalid_argument naming the lowest bad item and keypoint
///    ("covs[3][5]: ..."), after all workers have stopped. Output buffers may then be partly written.
///
/// Usage:
/// \code
///   PoseEstimator<PinholeObjective<HuberLoss>, EpnpInitializer> prototype(
///       PinholeObjective<HuberLoss>(camera, points, HuberLoss(1.345)), EpnpInitializer(camera, points));
///   PredictionBatch in{B, N, means, covs};                // caller memory, row-major doubles
///   std::vector<double> R(B * 9), t(B * 3), J(B * 6 * 2 * N);
///   std::vector<PipelineStatus> status(B);
///   PoseBatchOutput out;
///   out.R = R.data(); out.t = t.data(); out.jacobian = J.data(); out.status = status.data();
///   estimate_batch<Tangent, MahalanobisScore>(prototype, in, q, PoseRegionOptions{}, out, {/*threads*/ 2});
/// \endcode
/// for_each_item() (pipeline/thread_pool.hpp) is the pool these run on.
///
/// Read next: `pipeline/correspondence_batch.hpp` (raw 2D-3D correspondences, per-item geometry)
/// and `pipeline/pose_estimator.hpp` (what each item runs).
#pragma once

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <limits>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "conformal_pose/calibration/keypoint_calibrator.hpp"
#include "conformal_pose/calibration/pose_scale_calibration.hpp"
#include "conformal_pose/core/common.hpp"
#include "conformal_pose/core/pose.hpp"
#include "conformal_pose/keypoints/keypoint_gaussian.hpp"
#include "conformal_pose/keypoints/keypoint_region.hpp"
#include "conformal_pose/pipeline/pose_calibration.hpp"
#include "conformal_pose/pipeline/pose_estimator.hpp"
#include "conformal_pose/pipeline/thread_pool.hpp"
#include "conformal_pose/propagation/pose_covariance.hpp"
#include "conformal_pose/propagation/pose_region.hpp"
#include "conformal_pose/rotation/euler_zyx.hpp"
#include "conformal_pose/rotation/so3.hpp"
#include "conformal_pose/scores/nonconformity_scores.hpp"

namespace conformal_pose {

/// Deprecated (one release): a batch item's status is a PipelineStatus, Error included.
using BatchItemStatus = PipelineStatus;

/// B instances of N Gaussian keypoint predictions in caller memory, row-major (C order) doubles.
struct PredictionBatch {
  std::size_t batch = 0;      ///< B, the number of instances
  std::size_t keypoints = 0;  ///< N per instance; must equal the estimator's size()
  const double* means = nullptr;  ///< [B][N][2] pixels
  const double* covs = nullptr;   ///< [B][N][2][2] pixels^2, symmetric positive definite
};

/// B instances of N ready-made keypoint balls (already calibrated; W_n = I / r_n^2, Sigma_x = r_n^2 I).
struct BallBatch {
  std::size_t batch = 0;      ///< B, the number of instances
  std::size_t keypoints = 0;  ///< N per instance; must equal the estimator's size()
  const double* centers = nullptr;  ///< [B][N][2] pixels
  const double* radii = nullptr;    ///< [B][N] pixels, > 0
};

/// Where estimate_batch writes, row-major; a null pointer is an output not wanted. Items that failed
/// get NaN in every number (R, t, J, covariance, regions) and their status; an unbounded region
/// (infinite quantile or scale) is a success with scale and volume +inf.
struct PoseBatchOutput {
  double* R = nullptr;                     ///< [B][3][3]
  double* t = nullptr;                     ///< [B][3] metres
  double* euler_zyx_deg = nullptr;         ///< [B][3] (yaw, pitch, roll), as the CLI's pose
  double* gradient_norm = nullptr;         ///< [B] |dO/dy| at the returned pose
  double* jacobian = nullptr;              ///< [B][6][2N] dy/dx in chart Param (deg) then t (m); columns u1,v1,..
  double* J_pose_keypoints = nullptr;      ///< [B][6][2N] the IFT Jacobian: tangent delta (rad) then t (m)
  double* H_yy = nullptr;                  ///< [B][6][6] the objective's Hessian at the pose (tangent chart)
  double* pose_covariance = nullptr;       ///< [B][6][6] Sigma_y in (Param deg, m)
  double* rotation_center = nullptr;       ///< [B][3] Param::center(R_hat), deg
  double* rotation_shape = nullptr;        ///< [B][3][3] rotation block shape, deg^2
  double* rotation_scale = nullptr;        ///< [B] the block's scale c (region = shape x c; +inf: unbounded)
  double* rotation_volume_deg3 = nullptr;  ///< [B] volume of the rotation ellipsoid, deg^3
  double* translation_center = nullptr;    ///< [B][3] t_hat, m
  double* translation_shape = nullptr;     ///< [B][3][3] translation block shape, m^2
  double* translation_scale = nullptr;     ///< [B] the block's scale c (+inf: unbounded)
  double* translation_volume_m3 = nullptr; ///< [B] volume of the translation ellipsoid, m^3
  /// The Joint rule's 6-D region (docs/design.md 9); NaN for the other rules, whose region is the two blocks.
  double* joint_center = nullptr;          ///< [B][6] rotation chart centre (deg), then t (m)
  double* joint_shape = nullptr;           ///< [B][6][6] D Sigma_y D, the block weights applied
  double* joint_scale = nullptr;           ///< [B] c (+inf: unbounded)
  double* joint_volume_deg3_m3 = nullptr;  ///< [B] volume of the 6-D ellipsoid, deg^3 m^3
  unsigned char* near_singularity = nullptr;  ///< [B] the rotation region nears its chart's singularity
  PipelineStatus* status = nullptr;        ///< [B]
  PoseRegionStatus* region_status = nullptr;  ///< [B]
  std::string* message = nullptr;          ///< [B] empty on success, else the failing stage's reason
};

/// What a batch call did, for logs: per-item outcomes are in PoseBatchOutput::status.
struct BatchSummary {
  std::size_t items = 0;      ///< B
  std::size_t succeeded = 0;  ///< items with status Success (an Unbounded region counts)
  unsigned threads = 1;       ///< threads used (batch_threads of the request)
};

namespace detail {

/// The per-thread state of estimate_batch: the estimator copy and reused scratch.
template <class Estimator>
struct PoseBatchWorker {
  Estimator estimator;
  KeypointPrediction<double> predictions;
  KeypointRegions<double> regions;
  PoseSolution solution;
  explicit PoseBatchWorker(const Estimator& e) : estimator(e) {
    predictions.resize(e.size());
    regions.resize(e.size());
    solution.ift.J_pose_keypoints.resize(6, e.options().ift.jacobian ? static_cast<Eigen::Index>(2 * e.size()) : 0);
    solution.ift.H_yx.resize(6, static_cast<Eigen::Index>(2 * e.size()));
    solution.reset();
  }
};

/// Marker for a bad-input exception (distinguished from a numerical exception inside the solve).
struct BatchInputError {
  std::string message;
};

template <int Rows, int Cols, class M>
void write_matrix(double* dst, const M& m) {
  for (int r = 0; r < Rows; ++r)
    for (int c = 0; c < Cols; ++c) dst[r * Cols + c] = m(r, c);
}

inline void fill_nan(double* p, std::size_t n) {
  if (p) std::fill(p, p + n, std::numeric_limits<double>::quiet_NaN());
}

inline void fill_item_nan(const PoseBatchOutput& o, std::size_t i, std::size_t N) {
  const std::size_t J = 12 * N;
  fill_nan(o.R ? o.R + 9 * i : nullptr, 9);
  fill_nan(o.t ? o.t + 3 * i : nullptr, 3);
  fill_nan(o.euler_zyx_deg ? o.euler_zyx_deg + 3 * i : nullptr, 3);
  fill_nan(o.gradient_norm ? o.gradient_norm + i : nullptr, 1);
  fill_nan(o.jacobian ? o.jacobian + J * i : nullptr, J);
  fill_nan(o.J_pose_keypoints ? o.J_pose_keypoints + J * i : nullptr, J);
  fill_nan(o.H_yy ? o.H_yy + 36 * i : nullptr, 36);
  fill_nan(o.pose_covariance ? o.pose_covariance + 36 * i : nullptr, 36);
  fill_nan(o.rotation_center ? o.rotation_center + 3 * i : nullptr, 3);
  fill_nan(o.rotation_shape ? o.rotation_shape + 9 * i : nullptr, 9);
  fill_nan(o.rotation_scale ? o.rotation_scale + i : nullptr, 1);
  fill_nan(o.rotation_volume_deg3 ? o.rotation_volume_deg3 + i : nullptr, 1);
  fill_nan(o.translation_center ? o.translation_center + 3 * i : nullptr, 3);
  fill_nan(o.translation_shape ? o.translation_shape + 9 * i : nullptr, 9);
  fill_nan(o.translation_scale ? o.translation_scale + i : nullptr, 1);
  fill_nan(o.translation_volume_m3 ? o.translation_volume_m3 + i : nullptr, 1);
  fill_nan(o.joint_center ? o.joint_center + 6 * i : nullptr, 6);
  fill_nan(o.joint_shape ? o.joint_shape + 36 * i : nullptr, 36);
  fill_nan(o.joint_scale ? o.joint_scale + i : nullptr, 1);
  fill_nan(o.joint_volume_deg3_m3 ? o.joint_volume_deg3_m3 + i : nullptr, 1);
  if (o.near_singularity) o.near_singularity[i] = 0;
}

/// Writes item i: the solution's pose and J, and the region (formed or not).
template <class Param>
void write_item(const PoseBatchOutput& o, std::size_t i, std::size_t N, const PoseSolution& s,
                const PoseRegion<Param>& region, PipelineStatus status, const std::string& message) {
  if (o.status) o.status[i] = status;
  if (o.region_status) o.region_status[i] = region.status;
  if (o.message) o.message[i] = message;
  if (status != PipelineStatus::Success) {
    fill_item_nan(o, i, N);
    return;
  }
  const Pose<double>& p = region.pose;
  const Eigen::Index cols = static_cast<Eigen::Index>(2 * N);
  if (o.R) write_matrix<3, 3>(o.R + 9 * i, p.R);
  if (o.t) write_matrix<3, 1>(o.t + 3 * i, p.t);
  if (o.euler_zyx_deg) write_matrix<3, 1>(o.euler_zyx_deg + 3 * i, Eigen::Vector3d(matrix_to_euler_zyx(p.R)));
  if (o.gradient_norm) o.gradient_norm[i] = s.refine.gradient_norm;
  // J as the solve formed it, or (IftOptions::jacobian = false) -H_inv H_yx here.
  const auto tangent_J = [&](auto&& dst, const Matrix6d& left) {
    if (s.ift.jacobian_formed)
      dst.noalias() = left * s.J_pose_keypoints();
    else
      dst.noalias() = (-left * s.ift.H_inv) * s.ift.H_yx;
  };
  if (o.jacobian) {
    // The same product as to_parameterization (the CLI's "jacobian"), into the caller's row-major rows.
    Eigen::Map<Eigen::Matrix<double, 6, Eigen::Dynamic, Eigen::RowMajor>> J(o.jacobian + 12 * N * i, 6, cols);
    tangent_J(J, J_pose_param_tangent<Param>(p.R));
  }
  if (o.J_pose_keypoints) {
    Eigen::Map<Eigen::Matrix<double, 6, Eigen::Dynamic, Eigen::RowMajor>> J(o.J_pose_keypoints + 12 * N * i, 6, cols);
    tangent_J(J, Matrix6d::Identity());
  }
  if (o.H_yy) write_matrix<6, 6>(o.H_yy + 36 * i, s.H_yy());
  if (o.pose_covariance) write_matrix<6, 6>(o.pose_covariance + 36 * i, region.covariance);
  if (o.rotation_center) write_matrix<3, 1>(o.rotation_center + 3 * i, region.rotation.center);
  if (o.rotation_shape) write_matrix<3, 3>(o.rotation_shape + 9 * i, region.rotation.shape);
  if (o.rotation_scale) o.rotation_scale[i] = region.rotation.scale;
  if (o.rotation_volume_deg3) o.rotation_volume_deg3[i] = region.rotation.volume();
  if (o.translation_center) write_matrix<3, 1>(o.translation_center + 3 * i, region.translation.center);
  if (o.translation_shape) write_matrix<3, 3>(o.translation_shape + 9 * i, region.translation.shape);
  if (o.translation_scale) o.translation_scale[i] = region.translation.scale;
  if (o.translation_volume_m3) o.translation_volume_m3[i] = region.translation.volume();
  const bool joint = region.rule == RegionRule::Joint;
  if (o.joint_center) {
    if (joint) write_matrix<6, 1>(o.joint_center + 6 * i, region.joint.center);
    else fill_nan(o.joint_center + 6 * i, 6);
  }
  if (o.joint_shape) {
    if (joint) write_matrix<6, 6>(o.joint_shape + 36 * i, region.joint.shape);
    else fill_nan(o.joint_shape + 36 * i, 36);
  }
  if (o.joint_scale) o.joint_scale[i] = joint ? region.joint.scale : std::numeric_limits<double>::quiet_NaN();
  if (o.joint_volume_deg3_m3)
    o.joint_volume_deg3_m3[i] = joint ? region.joint.volume() : std::numeric_limits<double>::quiet_NaN();
  if (o.near_singularity) o.near_singularity[i] = region.near_singularity ? 1 : 0;
}

inline std::string item_name(const char* array, std::size_t i, std::size_t n) {
  return std::string(array) + "[" + to_string(i) + "][" + to_string(n) + "]";
}

/// Keypoint n of item i from a flat mean (2 values, named `mean_array` in errors) and covariance
/// (4 values, row-major; nullptr: the identity), validated by KeypointGaussian; throws BatchInputError.
inline KeypointGaussian<double> load_gaussian(const double* mean, const double* cov, const char* mean_array,
                                              std::size_t i, std::size_t n) {
  const Eigen::Vector2d x(mean[0], mean[1]);
  if (!all_finite(x)) throw BatchInputError{item_name(mean_array, i, n) + ": not finite"};
  Eigen::Matrix2d S = Eigen::Matrix2d::Identity();
  if (cov) S << cov[0], cov[1], cov[2], cov[3];
  try {
    return KeypointGaussian<double>(x, S);
  } catch (const std::exception& e) {
    throw BatchInputError{item_name("covs", i, n) + ": " + e.what()};
  }
}

/// Item i's pose from row-major R [B][3][3] and t [B][3], checked; throws BatchInputError naming
/// `R_array`[i] (not a rotation, with its orthonormality error) or `t_array`[i] (not finite).
template <class U = void>
Pose<double> load_pose(const double* R, const double* t, std::size_t i, const char* R_array, const char* t_array) {
  Deferred<U, Pose<double>> pose;  // deferred to the call (core/common.hpp)
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) pose.R(r, c) = R[9 * i + 3 * r + c];
    pose.t(r) = t[3 * i + r];
  }
  if (!all_finite(pose.R) || !is_rotation(pose.R))
    throw BatchInputError{std::string(R_array) + "[" + to_string(i) + "]: not a rotation (max |R^T R - I| = " +
                          to_string(orthonormality_error(pose.R)) + ")"};
  if (!all_finite(pose.t)) throw BatchInputError{std::string(t_array) + "[" + to_string(i) + "]: not finite"};
  return pose;
}

/// Item i of a prediction batch into `out`; throws BatchInputError.
inline void load_predictions(const PredictionBatch& in, std::size_t i, KeypointPrediction<double>& out) {
  const std::size_t N = in.keypoints;
  for (std::size_t n = 0; n < N; ++n) {
    const std::size_t k = N * i + n;
    out[n] = load_gaussian(in.means + 2 * k, in.covs + 4 * k, "means", i, n);
  }
}

inline void load_balls(const BallBatch& in, std::size_t i, KeypointRegions<double>& out) {
  const std::size_t N = in.keypoints;
  for (std::size_t n = 0; n < N; ++n) {
    const double* c = in.centers + 2 * (N * i + n);
    const Eigen::Vector2d center(c[0], c[1]);
    if (!all_finite(center)) throw BatchInputError{item_name("centers", i, n) + ": not finite"};
    try {
      out[n] = KeypointRegion<double>::ball(center, in.radii[N * i + n]);
    } catch (const std::exception& e) {
      throw BatchInputError{std::string("radii[") + to_string(i) + "][" + to_string(n) + "]: " + e.what()};
    }
  }
}

/// Runs the pool with `item(worker, i)`; bad input (BatchInputError) of the lowest item becomes
/// invalid_argument once every worker has stopped. Returns the other exceptions, one per item.
template <class Worker, class Item>
std::vector<BatchError> run_checked_items(std::size_t B, const Worker& prototype, const BatchOptions& options, Item&& item) {
  std::vector<std::pair<std::size_t, std::string>> bad;
  std::mutex bad_mutex;
  auto errors = for_each_item(
      B, prototype,
      [&](Worker& w, std::size_t i) {
        try {
          item(w, i);
        } catch (const BatchInputError& e) {
          std::lock_guard<std::mutex> lock(bad_mutex);
          bad.emplace_back(i, e.message);
        }
      },
      options);
  if (!bad.empty()) {
    const auto first = std::min_element(bad.begin(), bad.end(), [](const auto& a, const auto& b) { return a.first < b.first; });
    throw_invalid(first->second);
  }
  return errors;
}

/// run_checked_items for the pose batches: `item(worker, i)` returns whether item i succeeded, and
/// an exception of item i other than bad input becomes its status Error.
template <class Worker, class Item>
BatchSummary run_pose_batch(std::size_t B, std::size_t N, const Worker& prototype, const PoseBatchOutput& out,
                            const BatchOptions& options, Item&& item) {
  std::atomic<std::size_t> succeeded{0};
  const auto errors = run_checked_items(B, prototype, options, [&](Worker& w, std::size_t i) {
    if (item(w, i)) succeeded.fetch_add(1, std::memory_order_relaxed);
  });
  for (const BatchError& e : errors) {
    if (out.status) out.status[e.index] = PipelineStatus::Error;
    if (out.region_status) out.region_status[e.index] = PoseRegionStatus::NotRun;
    if (out.message) out.message[e.index] = e.message;
    fill_item_nan(out, e.index, N);
  }
  BatchSummary s;
  s.items = B;
  s.succeeded = succeeded.load();
  s.threads = batch_threads(options.threads, B);
  return s;
}

inline void check_batch_shape(std::size_t B, std::size_t N, std::size_t expected_N, const void* a, const void* b) {
  if (N != expected_N)
    throw_invalid("batch: keypoints per item do not match the estimator's " + to_string(expected_N) + " correspondences", N);
  if (B > 0 && (a == nullptr || b == nullptr)) throw_invalid("batch: an input array is null");
}

/// Finishes one solved item as DeterministicPoseRegion does: region from the solution, RegionFailed
/// unless it was formed (Unbounded counts as success).
template <class Param>
bool finish_item(const PoseBatchOutput& out, std::size_t i, std::size_t N, const PoseSolution& s,
                 const KeypointRegions<double>& regions, const PoseRegionOptions& region_options) {
  if (!s.ok()) {
    PoseRegion<Param> none;
    write_item<Param>(out, i, N, s, none, s.status, s.message);
    return false;
  }
  const PoseRegion<Param> region = make_pose_region<Param>(s.pose(), s.ift, regions, region_options);
  if (!region.formed()) {
    write_item<Param>(out, i, N, s, region, PipelineStatus::RegionFailed, "region: " + region.message);
    return false;
  }
  write_item<Param>(out, i, N, s, region, PipelineStatus::Success, std::string());
  return true;
}

}  // namespace detail

/// B prediction instances: keypoints = means, W_n = Sigma_n^-1, keypoint regions from the quantile q
/// under Score (KeypointCalibrator<Score>::regions; q = +inf gives unbounded regions), then the pose
/// region in chart Param under `region_options`. The numbers of DeterministicPoseRegion<Param, Loss>
/// (and of `conformal-pose region`) for every item.
/// @tparam Param rotation chart of the regions and of PoseBatchOutput::jacobian.
/// @tparam Score nonconformity score the quantile q belongs to (e.g. MahalanobisScore).
/// @param prototype the configured estimator, copied once per thread (never modified).
/// @param in B x N predictions; N must equal prototype.size() and the arrays be non-null if B > 0.
/// @param q calibrated keypoint quantile under Score, > 0 (+inf allowed; NaN throws).
/// @param region_options region rule and scales, checked once (check_pose_region_options).
/// @param out the arrays to fill (null members are skipped), each sized for B items.
/// @param options thread count and chunk size.
/// @return items, successes and threads used.
/// @throws invalid_argument for misuse or bad input (see the file comment), naming the lowest bad
///   item; numerical failures are per-item statuses instead.
template <class Param, class Score, class Objective, class Initializer>
BatchSummary estimate_batch(const PoseEstimator<Objective, Initializer>& prototype, const PredictionBatch& in, double q,
                            const PoseRegionOptions& region_options, const PoseBatchOutput& out,
                            const BatchOptions& options = {}) {
  CONFORMAL_POSE_CHECK_SCORE(Score);
  using Worker = detail::PoseBatchWorker<PoseEstimator<Objective, Initializer>>;
  detail::check_batch_shape(in.batch, in.keypoints, prototype.size(), in.means, in.covs);
  if (std::isnan(q) || !(q > 0.0)) detail::throw_invalid("quantile must be positive (+inf allowed)", q);
  check_pose_region_options(region_options);  // misuse, not an item's failure: once per batch
  const std::size_t N = in.keypoints;
  const Worker proto(prototype);
  return detail::run_pose_batch(in.batch, N, proto, out, options, [&](Worker& w, std::size_t i) {
    detail::load_predictions(in, i, w.predictions);
    for (std::size_t n = 0; n < N; ++n) w.regions[n] = score_region<Score>(w.predictions[n], q);
    w.estimator.observe(w.predictions);
    w.estimator.solve_into(w.solution);
    return detail::finish_item<Param>(out, i, N, w.solution, w.regions, region_options);
  });
}

/// B ball instances (the baseline's data): keypoints = centres, W_n = I / r_n^2, Sigma_x = r_n^2 I.
/// @tparam Param rotation chart of the regions and of PoseBatchOutput::jacobian.
/// @param prototype the configured estimator, copied once per thread.
/// @param in B x N balls; N must equal prototype.size(), radii > 0 and finite.
/// @param region_options region rule and scales, checked once.
/// @param out the arrays to fill (null members are skipped), each sized for B items.
/// @param options thread count and chunk size.
/// @return items, successes and threads used.
/// @throws invalid_argument for misuse or bad input, naming the lowest bad item.
template <class Param, class Objective, class Initializer>
BatchSummary estimate_batch(const PoseEstimator<Objective, Initializer>& prototype, const BallBatch& in,
                            const PoseRegionOptions& region_options, const PoseBatchOutput& out,
                            const BatchOptions& options = {}) {
  using Worker = detail::PoseBatchWorker<PoseEstimator<Objective, Initializer>>;
  detail::check_batch_shape(in.batch, in.keypoints, prototype.size(), in.centers, in.radii);
  check_pose_region_options(region_options);  // misuse, not an item's failure: once per batch
  const std::size_t N = in.keypoints;
  const Worker proto(prototype);
  return detail::run_pose_batch(in.batch, N, proto, out, options, [&](Worker& w, std::size_t i) {
    detail::load_balls(in, i, w.regions);
    w.estimator.observe(w.regions);
    w.estimator.solve_into(w.solution);
    return detail::finish_item<Param>(out, i, N, w.solution, w.regions, region_options);
  });
}

/// The PoseConformal calibration records of M instances (pipeline/pose_calibration.hpp, item by item
/// on the pool): the estimate from predictions i, its Unit-rule region in chart Param from the
/// keypoint regions at quantile q under Score, and the true pose (R_gt [M][3][3], t_gt [M][3]).
/// A failed item gives an invalid record (+inf score). Throws invalid_argument on bad input.
/// @tparam Param rotation chart of the records.
/// @tparam Score nonconformity score the quantile q belongs to.
/// @param prototype the configured estimator, copied once per thread.
/// @param in M x N predictions of the calibration set.
/// @param q keypoint quantile under Score, > 0 (+inf allowed).
/// @param R_gt [M][3][3] true rotations, row-major; each must be a rotation.
/// @param t_gt [M][3] true translations (m); finite.
/// @param options thread count and chunk size.
/// @param symmetries the object's symmetry group: each record then also holds the errors against
///   the other equivalents R_gt * S (make_pose_calibration_record); the identity alone (the
///   default) gives the plain records.
/// @return M records in item order, for calibrate_pose_scales(records, epsilon, rule).
template <class Param, class Score, class Objective, class Initializer>
std::vector<PoseCalibrationRecord> pose_calibration_records_batch(const PoseEstimator<Objective, Initializer>& prototype,
                                                                  const PredictionBatch& in, double q, const double* R_gt,
                                                                  const double* t_gt, const BatchOptions& options = {},
                                                                  const SymmetryGroup& symmetries = SymmetryGroup()) {
  CONFORMAL_POSE_CHECK_SCORE(Score);
  using Worker = detail::PoseBatchWorker<PoseEstimator<Objective, Initializer>>;
  detail::check_batch_shape(in.batch, in.keypoints, prototype.size(), in.means, in.covs);
  if (in.batch > 0 && (R_gt == nullptr || t_gt == nullptr)) detail::throw_invalid("batch: R_gt or t_gt is null");
  if (std::isnan(q) || !(q > 0.0)) detail::throw_invalid("quantile must be positive", q);
  const std::size_t N = in.keypoints;
  std::vector<PoseCalibrationRecord> records(in.batch);
  const Worker proto(prototype);
  PoseBatchOutput none;
  detail::run_pose_batch(in.batch, N, proto, none, options, [&](Worker& w, std::size_t i) {
    const Pose<double> gt = detail::load_pose(R_gt, t_gt, i, "R_gt", "t_gt");
    detail::load_predictions(in, i, w.predictions);
    for (std::size_t n = 0; n < N; ++n) w.regions[n] = score_region<Score>(w.predictions[n], q);
    w.estimator.observe(w.predictions);
    w.estimator.solve_into(w.solution);
    records[i] = pose_calibration_record<Param>(w.solution, w.regions, gt, symmetries);
    return records[i].valid;
  });
  return records;
}

}  // namespace conformal_pose
