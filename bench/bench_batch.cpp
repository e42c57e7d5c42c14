// The batch entry point (pipeline/batch.hpp) against the single call, in one program: B = 1024
// instances of N = 9 keypoints, every item its own noise draw on the bench_region scene geometry
// (LINEMOD camera, a 20 cm object 1 m away, 3 px anisotropic noise, Mahalanobis regions at q = 3).
//   BM_SingleCall: one PoseEstimator::estimate + make_pose_region per item, the same B items in a loop
//                  (what a user writes without the batch API); time per batch of B.
//   BM_Batch/threads: estimate_batch over the B items; time per batch of B (real time: threads).
//   BM_CorrespondenceBatch/N/J: estimate_correspondence_batch, what Python's pnp_batch and the torch
//                  layer run: B = 32 items of N raw correspondences, each item its own object points
//                  (as dense methods' coordinate maps are), Huber, one thread, no region; J = 1 also
//                  forms the 6 x 2N J_pose_keypoints, J = 0 the pose and H_yy alone.
// Goals (issue 12): BM_Batch/1 within 5 % of BM_SingleCall; BM_Batch/2 >= 1.7x faster than BM_Batch/1.
//   BM_CorrespondenceBackward/N/geometry: correspondence_batch_backward on BM_CorrespondenceBatch's
//                  items, from their poses and H_yy: dL/dx2d and dL/dcov (the torch layer's backward,
//                  without J); geometry = 1 also dL/dx3d and dL/dK.
// Counter us_per_instance is the time per item, ns_per_keypoint per item and correspondence.
#include <benchmark/benchmark.h>

#include <limits>
#include <random>
#include <vector>

#include "conformal_pose/calibration/keypoint_calibrator.hpp"
#include "conformal_pose/pipeline/batch.hpp"
#include "conformal_pose/pipeline/correspondence_batch.hpp"
#include "conformal_pose/pipeline/pose_estimator.hpp"

using namespace conformal_pose;

namespace {

constexpr std::size_t kB = 1024;
constexpr int kN = 9;
constexpr double kQ = 3.0;

using Estimator = PoseEstimator<PinholeObjective<HuberLoss>, EpnpInitializer>;

struct BatchScene {
  PinholeCamera<double> camera{572.4114, 573.57043, 325.2611, 242.04899};  // LINEMOD
  std::vector<Eigen::Vector3d> points;
  std::vector<double> means, covs;  // [B][N][2], [B][N][2][2]
};

// The pose of both scenes (bench_region's).
Pose<double> scene_truth() {
  Pose<double> truth;
  truth.R = so3_exp(Eigen::Vector3d(0.4, -0.3, 0.2));
  truth.t = Eigen::Vector3d(0.05, -0.03, 1.0);
  return truth;
}

const BatchScene& scene() {
  static const BatchScene s = [] {
    BatchScene s;
    std::mt19937_64 rng(1000 + kN);
    std::uniform_real_distribution<double> u(-0.1, 0.1);
    std::normal_distribution<double> g(0.0, 1.0);
    const Pose<double> truth = scene_truth();
    for (int n = 0; n < kN; ++n) s.points.emplace_back(u(rng), u(rng), u(rng));
    for (std::size_t b = 0; b < kB; ++b)
      for (int n = 0; n < kN; ++n) {
        const Eigen::Vector2d x = s.camera(Eigen::Vector3d(truth.transform(s.points[static_cast<std::size_t>(n)])));
        s.means.push_back(x(0) + 3 * g(rng));
        s.means.push_back(x(1) + 2 * g(rng));
        for (double c : {9.0, 1.0, 1.0, 4.0}) s.covs.push_back(c);
      }
    return s;
  }();
  return s;
}

Estimator make_estimator(const BatchScene& s) {
  return Estimator(PinholeObjective<HuberLoss>(s.camera, s.points, HuberLoss(1.345)), EpnpInitializer(s.camera, s.points));
}

// The counters of every benchmark here: B items of N keypoints, the share that succeeded, and the
// time per item and per keypoint (seconds, inverted rates: bench/report.py prints ns_per_* in ns).
void set_counters(benchmark::State& state, std::size_t B, std::size_t N, std::size_t ok, std::size_t runs) {
  state.counters["B"] = double(B);
  state.counters["N"] = double(N);
  state.counters["success"] = runs ? double(ok) / double(runs) : 0.0;
  state.counters["us_per_instance"] =
      benchmark::Counter(double(B) * 1e-6, benchmark::Counter::kIsIterationInvariantRate | benchmark::Counter::kInvert);
  state.counters["ns_per_keypoint"] =
      benchmark::Counter(double(B * N), benchmark::Counter::kIsIterationInvariantRate | benchmark::Counter::kInvert);
}

// The reference: the single-call API in a loop over the same items (KeypointGaussian construction,
// calibrated regions, estimate, region in the tangent chart), results kept like the batch keeps them.
void BM_SingleCall(benchmark::State& state) {
  const BatchScene& s = scene();
  Estimator est = make_estimator(s);
  KeypointPrediction<double> pred(kN);
  KeypointRegions<double> regions(kN);
  std::vector<double> volumes(kB);
  std::size_t ok = 0, runs = 0;
  for (auto _ : state) {
    for (std::size_t b = 0; b < kB; ++b) {
      for (int n = 0; n < kN; ++n) {
        const std::size_t k = b * kN + static_cast<std::size_t>(n);
        Eigen::Matrix2d cov;
        cov << s.covs[4 * k], s.covs[4 * k + 1], s.covs[4 * k + 2], s.covs[4 * k + 3];
        pred[static_cast<std::size_t>(n)] = KeypointGaussian<double>(Eigen::Vector2d(s.means[2 * k], s.means[2 * k + 1]), cov);
        regions[static_cast<std::size_t>(n)] = score_region<MahalanobisScore>(pred[static_cast<std::size_t>(n)], kQ);
      }
      const PoseSolution& sol = est.estimate(pred);
      const PoseRegion<Tangent> r = make_pose_region<Tangent>(sol, regions);
      volumes[b] = r.rotation.volume();
      ok += r.formed();
      ++runs;
    }
    benchmark::DoNotOptimize(volumes.data());
  }
  set_counters(state, kB, kN, ok, runs);
}
BENCHMARK(BM_SingleCall)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_Batch(benchmark::State& state) {
  const BatchScene& s = scene();
  const Estimator est = make_estimator(s);
  const PredictionBatch in{kB, kN, s.means.data(), s.covs.data()};
  std::vector<double> R(kB * 9), t(kB * 3), cov(kB * 36), rv(kB), tv(kB), rs(kB * 9), ts(kB * 9);
  std::vector<PipelineStatus> status(kB);
  PoseBatchOutput out;
  out.R = R.data();
  out.t = t.data();
  out.pose_covariance = cov.data();
  out.rotation_shape = rs.data();
  out.translation_shape = ts.data();
  out.rotation_volume_deg3 = rv.data();
  out.translation_volume_m3 = tv.data();
  out.status = status.data();
  BatchOptions options;
  options.threads = static_cast<unsigned>(state.range(0));
  std::size_t ok = 0, runs = 0;
  for (auto _ : state) {
    const BatchSummary sum = estimate_batch<Tangent, MahalanobisScore>(est, in, kQ, PoseRegionOptions{}, out, options);
    benchmark::DoNotOptimize(rv.data());
    ok += sum.succeeded;
    runs += sum.items;
  }
  state.counters["threads"] = double(state.range(0));
  set_counters(state, kB, kN, ok, runs);
}
BENCHMARK(BM_Batch)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();

constexpr std::size_t kDenseB = 32;

struct DenseScene {
  std::vector<double> x2d, x3d, covs;  // [B][N][2], [B][N][3], [B][N][2][2]
  double K[9] = {572.4114, 0.0, 325.2611, 0.0, 573.57043, 242.04899, 0.0, 0.0, 1.0};  // LINEMOD
};

// The bench_region scene drawn anew for every item: its own N object points in a 20 cm cube, the
// same pose, 3 px / 2 px noise, one covariance for all.
DenseScene make_dense_scene(std::size_t N) {
  DenseScene s;
  std::mt19937_64 rng(3000 + N);
  std::uniform_real_distribution<double> u(-0.1, 0.1);
  std::normal_distribution<double> g(0.0, 1.0);
  const PinholeCamera<double> camera(s.K[0], s.K[4], s.K[2], s.K[5]);
  const Pose<double> truth = scene_truth();
  for (std::size_t k = 0; k < kDenseB * N; ++k) {
    const Eigen::Vector3d z(u(rng), u(rng), u(rng));
    const Eigen::Vector2d x = camera(Eigen::Vector3d(truth.transform(z)));
    s.x3d.insert(s.x3d.end(), {z(0), z(1), z(2)});
    s.x2d.insert(s.x2d.end(), {x(0) + 3 * g(rng), x(1) + 2 * g(rng)});
    s.covs.insert(s.covs.end(), {9.0, 1.0, 1.0, 4.0});
  }
  return s;
}

CorrespondenceBatch dense_batch(const DenseScene& s, std::size_t N) {
  CorrespondenceBatch in;
  in.batch = kDenseB;
  in.keypoints = N;
  in.x2d = s.x2d.data();
  in.x3d = s.x3d.data();
  in.x3d_per_item = true;
  in.K = s.K;
  in.covs = s.covs.data();
  return in;
}

void BM_CorrespondenceBatch(benchmark::State& state) {
  const std::size_t N = static_cast<std::size_t>(state.range(0));
  const bool jacobian = state.range(1) != 0;
  const DenseScene s = make_dense_scene(N);
  const CorrespondenceBatch in = dense_batch(s, N);
  std::vector<double> R(kDenseB * 9), t(kDenseB * 3), H(kDenseB * 36), J(jacobian ? kDenseB * 12 * N : 0);
  std::vector<PipelineStatus> status(kDenseB);
  PoseBatchOutput out;
  out.R = R.data();
  out.t = t.data();
  out.H_yy = H.data();
  out.J_pose_keypoints = jacobian ? J.data() : nullptr;
  out.status = status.data();
  EstimatorOptions estimator_options;
  estimator_options.ift.jacobian = jacobian;  // J:0 skips forming J in the IFT too, not only its copy
  std::size_t ok = 0, runs = 0;
  for (auto _ : state) {
    const BatchSummary sum = estimate_correspondence_batch<Tangent, MahalanobisScore>(
        HuberLoss(1.345), in, std::numeric_limits<double>::infinity(), PoseRegionOptions{}, out, BatchOptions{1},
        estimator_options);
    benchmark::DoNotOptimize(t.data());
    ok += sum.succeeded;
    runs += sum.items;
  }
  set_counters(state, kDenseB, N, ok, runs);
}
BENCHMARK(BM_CorrespondenceBatch)
    ->ArgsProduct({{64, 512, 4096}, {0, 1}})
    ->ArgNames({"N", "J"})
    ->Unit(benchmark::kMillisecond);

// The backward of the same batch (what the torch layer's backward runs for x2d and cov): from the
// forward's poses and H_yy and a unit upstream gradient, dL/dx2d and dL/dcov of every item, and
// with geometry = 1 dL/dx3d and dL/dK too (x3d and K requiring grad as well).
void BM_CorrespondenceBackward(benchmark::State& state) {
  const std::size_t N = static_cast<std::size_t>(state.range(0));
  const DenseScene s = make_dense_scene(N);
  const CorrespondenceBatch in = dense_batch(s, N);
  const HuberLoss loss(1.345);
  std::vector<double> R(kDenseB * 9), t(kDenseB * 3), H(kDenseB * 36), g(kDenseB * 6, 1.0);
  std::vector<PipelineStatus> status(kDenseB);
  PoseBatchOutput fwd;
  fwd.R = R.data();
  fwd.t = t.data();
  fwd.H_yy = H.data();
  fwd.status = status.data();
  EstimatorOptions estimator_options;
  estimator_options.ift.jacobian = false;
  const BatchSummary solved = estimate_correspondence_batch<Tangent, MahalanobisScore>(
      loss, in, std::numeric_limits<double>::infinity(), PoseRegionOptions{}, fwd, BatchOptions{1}, estimator_options);
  std::vector<unsigned char> ok(kDenseB);
  for (std::size_t i = 0; i < kDenseB; ++i) ok[i] = status[i] == PipelineStatus::Success;
  const bool geometry = state.range(1) != 0;
  std::vector<double> gx(kDenseB * N * 2), gc(kDenseB * N * 4), gz(geometry ? kDenseB * N * 3 : 0), gK(9);
  CorrespondenceBatchUpstream up;
  up.R = R.data();
  up.t = t.data();
  up.H_yy = H.data();
  up.grad_pose = g.data();
  up.ok = ok.data();
  CorrespondenceBatchGradients out;
  out.x2d = gx.data();
  out.covs = gc.data();
  if (geometry) {
    out.x3d = gz.data();  // [B][N][3]: the dense scene's object points are per item
    out.K = gK.data();    // [3][3]: one camera, the sum over the items
  }
  std::size_t runs = 0;
  for (auto _ : state) {
    correspondence_batch_backward(loss, in, up, out, BatchOptions{1});
    benchmark::DoNotOptimize(gx.data());
    benchmark::DoNotOptimize(gc.data());
    runs += kDenseB;
  }
  set_counters(state, kDenseB, N, solved.succeeded * (runs / kDenseB), runs);
}
BENCHMARK(BM_CorrespondenceBackward)
    ->ArgsProduct({{512, 4096}, {0, 1}})
    ->ArgNames({"N", "geometry"})
    ->Unit(benchmark::kMillisecond);

}  // namespace

BENCHMARK_MAIN();
