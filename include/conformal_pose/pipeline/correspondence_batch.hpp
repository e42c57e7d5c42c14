/// @file
/// Batch PnP over raw 2D-3D correspondences: B items, each with its own camera and object points
/// or one shared by all, an optional covariance and an optional scalar weight per keypoint. What a
/// training loop has (conformal_pose.torch.pnp is built on it), and what dense methods have (object
/// coordinates differ per image).
///
/// Item i solves O(y) = sum_n rho(r_n^T W_n r_n), r_n = pi_i(R z_in + t) - x_in, with
/// W_n = w_in Sigma_in^-1 (Sigma = I px^2 when no covariance is given, w = 1 when no weight is), by
/// the PoseEstimator<PinholeObjective<Loss>, EpnpInitializer> pipeline: EPnP, LM, exact IFT. The
/// keypoint regions for the pose region are those of the *unweighted* Gaussians (x_in, Sigma_in)
/// at the quantile q under Score (q = +inf: unbounded regions, the region is Unbounded and
/// still a success; use it when only the pose and J are wanted).
///
/// Same policies as pipeline/batch.hpp: one status per item, a failed item's numbers NaN, results
/// bit-identical for any thread count, bad input (non-finite numbers, a non-SPD covariance, a weight
/// <= 0, a camera matrix that is not [[fx, s, cx], [0, fy, cy], [0, 0, 1]]) thrown as
/// invalid_argument naming the lowest bad item ("K[3]: ...", "weights[2][5]: ...").
///
/// Usage:
/// \code
///   CorrespondenceBatch in;
///   in.batch = B; in.keypoints = N;
///   in.x2d = x2d;                            // [B][N][2]
///   in.x3d = x3d; in.x3d_per_item = false;   // [N][3] shared
///   in.K = K; in.K_per_item = true;          // [B][3][3]
///   PoseBatchOutput out; out.R = R; out.t = t; out.J_pose_keypoints = J; out.status = status;
///   estimate_correspondence_batch<Tangent, MahalanobisScore>(HuberLoss(1.345), in, kInf, {}, out);
/// \endcode
///
/// The backward, correspondence_batch_backward(): from an upstream gradient of the poses, the
/// gradients of x2d, the covariances, the weights, the object points and the intrinsics, in one
/// O(N) pass per item and without J (ift/ift_adjoint.hpp).
///
/// Read next: `pipeline/batch.hpp` (PoseBatchOutput), `pipeline/thread_pool.hpp` (BatchOptions, the
/// pool) and `objective/pinhole_objective.hpp` (the objective each item solves).
#pragma once

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <limits>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "conformal_pose/camera/pinhole.hpp"
#include "conformal_pose/core/common.hpp"
#include "conformal_pose/ift/ift_adjoint.hpp"
#include "conformal_pose/keypoints/keypoint_gaussian.hpp"
#include "conformal_pose/keypoints/keypoint_region.hpp"
#include "conformal_pose/objective/pinhole_objective.hpp"
#include "conformal_pose/pipeline/batch.hpp"
#include "conformal_pose/pipeline/pose_estimator.hpp"
#include "conformal_pose/pipeline/thread_pool.hpp"
#include "conformal_pose/pnp/initializers.hpp"
#include "conformal_pose/rotation/so3.hpp"
#include "conformal_pose/scores/nonconformity_scores.hpp"

namespace conformal_pose {

/// B items of N correspondences in caller memory, row-major doubles.
struct CorrespondenceBatch {
  std::size_t batch = 0;            ///< B, the number of items
  std::size_t keypoints = 0;        ///< N per item, >= 4 (EPnP)
  const double* x2d = nullptr;      ///< [B][N][2] pixels
  const double* x3d = nullptr;      ///< [N][3] (shared) or [B][N][3] metres
  bool x3d_per_item = false;        ///< true: x3d is [B][N][3], one object per item; false: [N][3] for all
  const double* K = nullptr;        ///< [3][3] (shared) or [B][3][3]
  bool K_per_item = false;          ///< true: K is [B][3][3], one camera per item; false: [3][3] for all
  const double* covs = nullptr;     ///< [B][N][2][2] px^2, SPD; null = identity
  const double* weights = nullptr;  ///< [B][N] > 0; null = 1
};

namespace detail {

/// Per-thread state: the estimator of the current geometry (rebuilt when the geometry is per item)
/// and reused scratch.
template <class Loss>
struct CorrespondenceWorker {
  Loss loss;
  EstimatorOptions options;
  std::optional<PinholePoseEstimator<Loss>> estimator;
  std::vector<Eigen::Vector3d> points;
  KeypointRegions<double> regions;
  PoseSolution solution;
  CorrespondenceWorker(const Loss& l, const EstimatorOptions& o, std::size_t N) : loss(l), options(o), points(N), regions(N) {
    solution.ift.J_pose_keypoints.resize(6, o.ift.jacobian ? static_cast<Eigen::Index>(2 * N) : 0);
    solution.ift.H_yx.resize(6, static_cast<Eigen::Index>(2 * N));
    solution.reset();
  }
};

inline PinholeCamera<double> batch_camera(const double* k, std::size_t i, bool per_item) {
  Eigen::Matrix3d K;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) K(r, c) = k[r * 3 + c];
  try {
    return PinholeCamera<double>(K);  // its own checks, under the batch's name for the array
  } catch (const std::exception& e) {
    throw BatchInputError{(per_item ? "K[" + to_string(i) + "]" : std::string("K")) + ": " + e.what()};
  }
}

inline void load_points(const double* x3d, std::size_t i, std::size_t N, bool per_item, std::vector<Eigen::Vector3d>& out) {
  const double* p = x3d + (per_item ? 3 * N * i : 0);
  for (std::size_t n = 0; n < N; ++n) {
    out[n] = Eigen::Vector3d(p[3 * n], p[3 * n + 1], p[3 * n + 2]);
    if (!all_finite(out[n]))
      throw BatchInputError{(per_item ? item_name("x3d", i, n) : "x3d[" + to_string(n) + "]") + ": not finite"};
  }
}

/// Item i's camera and object points (item 0's for an array that is not per item), checked; throws
/// BatchInputError. The forward and the backward load the same geometry by it.
inline PinholeCamera<double> load_geometry(const CorrespondenceBatch& in, std::size_t i, std::vector<Eigen::Vector3d>& points) {
  PinholeCamera<double> camera = batch_camera(in.K + (in.K_per_item ? 9 * i : 0), i, in.K_per_item);
  load_points(in.x3d, i, in.keypoints, in.x3d_per_item, points);
  return camera;
}

/// The geometry of a batch whose x3d and K are shared by all items, loaded once before the items
/// run; bad input there is the batch's, not an item's, so it throws invalid_argument.
inline PinholeCamera<double> load_shared_geometry(const CorrespondenceBatch& in, std::vector<Eigen::Vector3d>& points) {
  try {
    return load_geometry(in, 0, points);
  } catch (const BatchInputError& e) {
    throw_invalid(e.message);
  }
}

/// Item i's weight (1 without weights), checked; throws BatchInputError.
inline double load_weight(const double* weights, std::size_t i, std::size_t n, std::size_t N) {
  if (!weights) return 1.0;
  const double weight = weights[N * i + n];
  if (!(weight > 0.0) || !std::isfinite(weight))
    throw BatchInputError{item_name("weights", i, n) + ": must be positive and finite, got " + to_string(weight)};
  return weight;
}

/// Sigma / w, the covariance the objective weights by (W = w Sigma^-1): the forward observes it
/// and the backward differentiates the W of it, so both have the same W by construction.
inline Eigen::Matrix2d weighted_covariance(const KeypointGaussian<double>& g, double weight) {
  return weight == 1.0 ? g.cov() : Eigen::Matrix2d(g.cov() / weight);
}

}  // namespace detail

/// The pipeline on every item of `in` (see the file comment), its pose region in chart Param under
/// `region_options` from the keypoint regions at quantile q under Score, into `out`.
/// With shared geometry (neither x3d_per_item nor K_per_item) the estimator is built once; else
/// each item builds its own.
/// @tparam Param rotation chart of the regions and of PoseBatchOutput::jacobian.
/// @tparam Score nonconformity score the quantile q belongs to (e.g. MahalanobisScore).
/// @tparam Loss robust loss of the objective (e.g. HuberLoss).
/// @param loss the loss, with its parameter, copied into every item's objective.
/// @param in the B items; N >= 4, and x2d, x3d, K non-null when B > 0.
/// @param q keypoint quantile under Score, > 0 (+inf: unbounded regions, pose and J only).
/// @param region_options region rule and scales, checked once.
/// @param out the arrays to fill (null members are skipped), each sized for B items.
/// @param options thread count and chunk size.
/// @param estimator_options refinement, IFT and Hessian settings of every item.
/// @return items, successes and threads used.
/// @throws invalid_argument for misuse or bad input (see the file comment), naming the lowest bad
///   item; numerical failures are per-item statuses instead.
template <class Param, class Score, class Loss>
BatchSummary estimate_correspondence_batch(const Loss& loss, const CorrespondenceBatch& in, double q,
                                           const PoseRegionOptions& region_options, const PoseBatchOutput& out,
                                           const BatchOptions& options = {}, const EstimatorOptions& estimator_options = {}) {
  CONFORMAL_POSE_CHECK_SCORE(Score);
  using Worker = detail::CorrespondenceWorker<Loss>;
  const std::size_t B = in.batch, N = in.keypoints;
  if (N < 4) detail::throw_invalid("correspondence batch: at least 4 correspondences per item are needed", N);
  if (B > 0 && (in.x2d == nullptr || in.x3d == nullptr || in.K == nullptr))
    detail::throw_invalid("correspondence batch: x2d, x3d or K is null");
  if (std::isnan(q) || !(q > 0.0)) detail::throw_invalid("quantile must be positive (+inf allowed)", q);
  check_pose_region_options(region_options);  // misuse, not an item's failure: once per batch
  const bool shared = !in.x3d_per_item && !in.K_per_item;
  Worker proto(loss, estimator_options, N);
  if (shared && B > 0) {
    // One geometry for all: checked and built once, copied to every worker.
    const PinholeCamera<double> cam = detail::load_shared_geometry(in, proto.points);
    proto.estimator.emplace(PinholeObjective<Loss>(cam, proto.points, loss), EpnpInitializer(cam, proto.points),
                            estimator_options);
  }
  return detail::run_pose_batch(B, N, proto, out, options, [&](Worker& w, std::size_t i) {
    if (!shared) {
      const PinholeCamera<double> cam = detail::load_geometry(in, i, w.points);
      w.estimator.emplace(PinholeObjective<Loss>(cam, w.points, w.loss), EpnpInitializer(cam, w.points), w.options);
    }
    for (std::size_t n = 0; n < N; ++n) {
      const std::size_t k = N * i + n;
      const KeypointGaussian<double> g =
          detail::load_gaussian(in.x2d + 2 * k, in.covs ? in.covs + 4 * k : nullptr, "x2d", i, n);
      const double weight = detail::load_weight(in.weights, i, n, N);
      w.regions[n] = score_region<Score>(g, q);
      w.estimator->observe(n, g.mean(), detail::weighted_covariance(g, weight));
    }
    w.estimator->solve_into(w.solution);
    return detail::finish_item<Param>(out, i, N, w.solution, w.regions, region_options);
  });
}

/// What correspondence_batch_backward reads besides the batch: the forward's results and the
/// upstream gradient of the poses, row-major.
struct CorrespondenceBatchUpstream {
  const double* R = nullptr;          ///< [B][3][3] the forward's rotations (PoseBatchOutput::R)
  const double* t = nullptr;          ///< [B][3] the forward's translations, m
  const double* H_yy = nullptr;       ///< [B][6][6] the forward's Hessians (PoseBatchOutput::H_yy)
  /// [B][6] dL/dy in the tangent chart R = Exp(delta) R_hat: per rad of delta, then per m of t.
  const double* grad_pose = nullptr;
  /// [B] zero: item i is not differentiated and gets zero gradients (a failed item); null: all are.
  const unsigned char* ok = nullptr;
};

/// Where correspondence_batch_backward writes, row-major; a null pointer is a gradient not wanted.
struct CorrespondenceBatchGradients {
  double* x2d = nullptr;      ///< [B][N][2] dL/dx2d, per px
  double* covs = nullptr;     ///< [B][N][2][2] dL/dcov on symmetric changes (symmetric); needs in.covs
  double* weights = nullptr;  ///< [B][N] dL/dweights; needs in.weights
  /// dL/dx3d, per m: [B][N][3] when in.x3d_per_item, else [N][3], the sum over the items.
  double* x3d = nullptr;
  /// dL/dK, per px: [B][3][3] when in.K_per_item, else [3][3], the sum over the items; the five
  /// intrinsics fx (0,0), skew (0,1), cx (0,2), fy (1,1), cy (1,2), the constant entries 0.
  double* K = nullptr;
};

/// The backward of estimate_correspondence_batch: dL/dx2d, dL/dcov, dL/dweights, dL/dx3d and dL/dK
/// of every item from the upstream gradient dL/dy of its pose, by the IFT at the forward's pose
/// (the same objective: W_n = w_n Sigma_n^-1, the same Loss), one pass over the correspondences
/// per item (ift/ift_adjoint.hpp). dL/dx2d equals J^T dL/dy with J the forward's J_pose_keypoints,
/// without forming J. A shared x3d or K gets the sum over the items, added in item order after
/// the pass, so results are bit-identical for any thread count.
/// @tparam Loss the forward's loss.
/// @param loss the forward's loss, with its parameter.
/// @param in the forward's batch (the same arrays; checked again for the items differentiated,
///   errors named as the forward's).
/// @param up the forward's R, t and H_yy of every item to differentiate, the upstream gradient,
///   and which items to differentiate.
/// @param out the gradients to write (null members are skipped), each sized as its member says.
/// @param options thread count and chunk size.
/// @throws invalid_argument for bad input naming the lowest bad item: the forward's checks, and
///   "R[i]" not a rotation, "t[i]" or "grad_pose[i]" not finite, "H_yy[i]" not positive definite,
///   an object point at depth <= 0 under (R[i], t[i]) (for an item differentiated); a gradient
///   asked for an input the batch does not have.
template <class Loss>
void correspondence_batch_backward(const Loss& loss, const CorrespondenceBatch& in, const CorrespondenceBatchUpstream& up,
                                   const CorrespondenceBatchGradients& out, const BatchOptions& options = {}) {
  const std::size_t B = in.batch, N = in.keypoints;
  if (N < 4) detail::throw_invalid("correspondence batch: at least 4 correspondences per item are needed", N);
  if (B > 0 && (in.x2d == nullptr || in.x3d == nullptr || in.K == nullptr || up.R == nullptr || up.t == nullptr ||
                up.H_yy == nullptr || up.grad_pose == nullptr))
    detail::throw_invalid("correspondence batch backward: x2d, x3d, K, R, t, H_yy or grad_pose is null");
  if (out.covs && !in.covs) detail::throw_invalid("correspondence batch backward: a covariance gradient needs covs");
  if (out.weights && !in.weights) detail::throw_invalid("correspondence batch backward: a weight gradient needs weights");
  struct Worker {
    std::optional<PinholeCamera<double>> camera;
    std::vector<Eigen::Vector3d> points;
  };
  // A shared x3d or K: each item's share first, summed in item order at the end.
  const bool geometry = out.x3d || out.K;
  std::vector<double> x3d_items(out.x3d && !in.x3d_per_item ? 3 * N * B : 0);
  std::vector<double> K_items(out.K && !in.K_per_item ? 9 * B : 0);
  double* const x3d_out = out.x3d ? (in.x3d_per_item ? out.x3d : x3d_items.data()) : nullptr;
  double* const K_out = out.K ? (in.K_per_item ? out.K : K_items.data()) : nullptr;
  const bool shared = !in.x3d_per_item && !in.K_per_item;
  Worker proto{std::nullopt, std::vector<Eigen::Vector3d>(N)};
  if (shared && B > 0) proto.camera.emplace(detail::load_shared_geometry(in, proto.points));
  const auto zero_item = [&](std::size_t i) {
    if (out.x2d) std::fill(out.x2d + 2 * N * i, out.x2d + 2 * N * (i + 1), 0.0);
    if (out.covs) std::fill(out.covs + 4 * N * i, out.covs + 4 * N * (i + 1), 0.0);
    if (out.weights) std::fill(out.weights + N * i, out.weights + N * (i + 1), 0.0);
    if (x3d_out) std::fill(x3d_out + 3 * N * i, x3d_out + 3 * N * (i + 1), 0.0);
    if (K_out) std::fill(K_out + 9 * i, K_out + 9 * (i + 1), 0.0);
  };
  const auto errors = detail::run_checked_items(B, proto, options, [&](Worker& w, std::size_t i) {
    if (up.ok && up.ok[i] == 0) {  // not differentiated: nothing of the item is read
      zero_item(i);
      return;
    }
    if (!shared) w.camera.emplace(detail::load_geometry(in, i, w.points));
    const Pose<double> pose = detail::load_pose(up.R, up.t, i, "R", "t");
    Matrix6d H;
    Vector6d g, v;
    for (int r = 0; r < 6; ++r) {
      for (int c = 0; c < 6; ++c) H(r, c) = up.H_yy[36 * i + 6 * r + c];
      g(r) = up.grad_pose[6 * i + r];
    }
    if (!all_finite(g)) throw detail::BatchInputError{"grad_pose[" + detail::to_string(i) + "]: not finite"};
    if (!ift_adjoint_direction(H, g, v))
      throw detail::BatchInputError{"H_yy[" + detail::to_string(i) +
                                    "]: not symmetric positive definite (not a successful item's Hessian)"};
    PinholeReprojectionTerm<Loss> term;
    term.camera = *w.camera;
    term.loss = loss;
    Eigen::Matrix3d dK = Eigen::Matrix3d::Zero();
    for (std::size_t n = 0; n < N; ++n) {
      const std::size_t k = N * i + n;
      term.z = w.points[n];
      const KeypointGaussian<double> kg =
          detail::load_gaussian(in.x2d + 2 * k, in.covs ? in.covs + 4 * k : nullptr, "x2d", i, n);
      const double weight = detail::load_weight(in.weights, i, n, N);
      term.W = weight_of_covariance(detail::weighted_covariance(kg, weight));
      const PinholeTermAdjoint a =
          geometry ? pinhole_term_adjoint<true>(term, pose, kg.mean(), v) : pinhole_term_adjoint(term, pose, kg.mean(), v);
      // The forward fails such an item (PointBehindCamera).
      if (!a.in_front)
        throw detail::BatchInputError{"R[" + detail::to_string(i) + "], t[" + detail::to_string(i) + "]: object point " +
                                      detail::to_string(n) + " is at depth " + detail::to_string(a.depth) +
                                      ", not in front of the camera"};
      if (out.x2d) {
        out.x2d[2 * k] = a.x(0);
        out.x2d[2 * k + 1] = a.x(1);
      }
      // W = w Sigma^-1: dW = -W dSigma W / w and dW = Sigma^-1 dw = W dw / w.
      if (out.covs) {
        const Eigen::Matrix2d M = term.W * a.W * term.W.transpose() / -weight;
        const Eigen::Matrix2d S = 0.5 * (M + M.transpose());
        for (int e = 0; e < 4; ++e) out.covs[4 * k + e] = S(e / 2, e % 2);
      }
      if (out.weights) out.weights[k] = a.W.cwiseProduct(term.W.transpose()).sum() / weight;
      if (x3d_out)
        for (int e = 0; e < 3; ++e) x3d_out[3 * k + e] = a.z(e);
      if (K_out) dK += a.K;
    }
    if (K_out)
      for (int e = 0; e < 9; ++e) K_out[9 * i + e] = dK(e / 3, e % 3);
  });
  if (!errors.empty())
    detail::throw_invalid("correspondence batch backward: item " + detail::to_string(errors.front().index) + ": " +
                          errors.front().message);
  if (!x3d_items.empty()) {
    std::fill(out.x3d, out.x3d + 3 * N, 0.0);
    for (std::size_t i = 0; i < B; ++i)
      for (std::size_t e = 0; e < 3 * N; ++e) out.x3d[e] += x3d_items[3 * N * i + e];
  }
  if (!K_items.empty()) {
    std::fill(out.K, out.K + 9, 0.0);
    for (std::size_t i = 0; i < B; ++i)
      for (std::size_t e = 0; e < 9; ++e) out.K[e] += K_items[9 * i + e];
  }
}

}  // namespace conformal_pose
