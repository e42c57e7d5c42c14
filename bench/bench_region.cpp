// The deterministic pose region end to end (EPnP + LM + IFT + Sigma_y + ellipsoids) against N, with
// OpenCV's solvePnP (pose only, no region) on the same scenes as the peer users know. Built twice:
// bench_region, and bench_region_fast_math with CONFORMAL_POSE_FAST_MATH (bench/CMakeLists.txt).
#include <benchmark/benchmark.h>

#include <cmath>
#include <random>
#include <utility>
#include <vector>

#ifdef CONFORMAL_POSE_HAVE_OPENCV
#include <opencv2/calib3d.hpp>
#endif

#include "conformal_pose/calibration/keypoint_calibrator.hpp"
#include "conformal_pose/pipeline/deterministic_region.hpp"

using namespace conformal_pose;

namespace {

struct Scene {
  PinholeCamera<double> camera{572.4114, 573.57043, 325.2611, 242.04899};  // LINEMOD
  std::vector<Eigen::Vector3d> points;
  Pose<double> truth;
  KeypointPrediction<double> predictions;
  KeypointRegions<double> regions;
};

// One fixed synthetic scene per N: a 20 cm object 1 m away, 3 px anisotropic noise, Mahalanobis regions.
Scene make_scene(int N) {
  std::mt19937_64 rng(1000 + N);
  std::uniform_real_distribution<double> u(-0.1, 0.1);
  std::normal_distribution<double> g(0.0, 1.0);
  Scene s;
  s.truth.R = so3_exp(Eigen::Vector3d(0.4, -0.3, 0.2));
  s.truth.t = Eigen::Vector3d(0.05, -0.03, 1.0);
  for (int n = 0; n < N; ++n) {
    s.points.emplace_back(u(rng), u(rng), u(rng));
    const Eigen::Vector2d x = s.camera(Eigen::Vector3d(s.truth.transform(s.points.back())));
    const Eigen::Matrix2d cov = (Eigen::Matrix2d() << 9.0, 1.0, 1.0, 4.0).finished();
    s.predictions.emplace_back(x + Eigen::Vector2d(3 * g(rng), 2 * g(rng)), cov);
  }
  s.regions = KeypointCalibrator<MahalanobisScore>::regions(s.predictions, 3.0);
  return s;
}

template <class Param>
void region_loop(benchmark::State& state, bool jacobian, KernelIsa isa = KernelIsa::Avx2Fma) {
  const Scene s = make_scene(static_cast<int>(state.range(0)));
  const KernelIsa old = limit_kernel_isa(isa);  // Avx2Fma: whatever this build and CPU can run
  typename DeterministicPoseRegion<Param, HuberLoss>::Options options;
  options.ift.jacobian = jacobian;
  DeterministicPoseRegion<Param, HuberLoss> est(s.camera, s.points, options);
  int ok = 0, runs = 0;
  for (auto _ : state) {
    const auto& r = est.estimate(s.predictions, s.regions);
    benchmark::DoNotOptimize(r.region.rotation.shape.data());
    ok += r.ok();
    ++runs;
  }
  state.SetLabel(to_string(kernel_isa()));
  limit_kernel_isa(old);
  state.counters["N"] = double(state.range(0));
  state.counters["success"] = double(ok) / runs;
  state.counters["ns_per_keypoint"] =
      benchmark::Counter(double(state.range(0)), benchmark::Counter::kIsIterationInvariantRate | benchmark::Counter::kInvert);
}
template <class Param>
void BM_DeterministicRegion(benchmark::State& state) {
  region_loop<Param>(state, true);
}
// The region without forming the 6 x 2N J (IftOptions::jacobian = false): Sigma_y from H_yx and
// H_yy^-1 directly, what a dense-N caller that wants the region only should run.
void BM_DeterministicRegion_NoJacobian(benchmark::State& state) { region_loop<EulerZYX>(state, false); }
BENCHMARK(BM_DeterministicRegion_NoJacobian)->Arg(9)->Arg(16)->Arg(64)->Arg(256)->Arg(1024)->Arg(4096)->Unit(benchmark::kMicrosecond);
// The region with the linearization kernel held to the build's own instruction set
// (limit_kernel_isa(Baseline): SSE2 in a default build), against BM_DeterministicRegion, which
// runs the AVX2 copy where the build carries one and the CPU has AVX2 (the label says which ran).
void BM_DeterministicRegion_Baseline(benchmark::State& state) { region_loop<EulerZYX>(state, true, KernelIsa::Baseline); }
BENCHMARK(BM_DeterministicRegion_Baseline)->Arg(9)->Arg(16)->Arg(64)->Arg(256)->Arg(1024)->Arg(4096)->Unit(benchmark::kMicrosecond);
#if CONFORMAL_POSE_DISPATCH_AVX2_FMA
// bench_region_fast_math: the exact AVX2 kernel in the fast-math build (limit_kernel_isa(Avx2)),
// against BM_DeterministicRegion, which runs the AVX2 and FMA copy on CPUs that have FMA.
void BM_DeterministicRegion_Exact(benchmark::State& state) { region_loop<EulerZYX>(state, true, KernelIsa::Avx2); }
BENCHMARK(BM_DeterministicRegion_Exact)->Arg(9)->Arg(16)->Arg(64)->Arg(256)->Arg(1024)->Arg(4096)->Unit(benchmark::kMicrosecond);
#endif
BENCHMARK_TEMPLATE(BM_DeterministicRegion, EulerZYX)
    ->Arg(4)->Arg(8)->Arg(9)->Arg(11)->Arg(16)->Arg(32)->Arg(64)->Arg(128)->Arg(256)->Arg(1024)->Arg(4096)->Unit(benchmark::kMicrosecond);
BENCHMARK_TEMPLATE(BM_DeterministicRegion, Tangent)->Arg(9)->Unit(benchmark::kMicrosecond);

// Tracking: LM + IFT + Sigma_y without EPnP, each frame started from the previous frame's
// estimate. The object moves along a closed loop of F = 32 frames (rotation ~1 degree and
// translation ~6 mm per frame, also from the last frame back to the first), with fresh 3 px
// noise per frame, so every solve starts away from its optimum as a tracker's would.
struct Track {
  Scene scene;  // camera and object points
  std::vector<KeypointPrediction<double>> predictions;
  std::vector<KeypointRegions<double>> regions;
  std::vector<Pose<double>> truths;
};

Track make_track(int N, int frames = 32) {
  Track tr;
  tr.scene = make_scene(N);
  std::mt19937_64 rng(2000 + N);
  std::normal_distribution<double> g(0.0, 1.0);
  const double two_pi = 6.283185307179586;
  for (int f = 0; f < frames; ++f) {
    const double a = two_pi * f / frames;
    Pose<double> p;
    p.R = so3_exp(Eigen::Vector3d(0.1 * std::cos(a), 0.1 * std::sin(a), 0.05 * std::sin(2 * a))) * tr.scene.truth.R;
    p.t = tr.scene.truth.t + Eigen::Vector3d(0.03 * std::cos(a), 0.03 * std::sin(a), 0.0);
    KeypointPrediction<double> pred;
    for (const auto& z : tr.scene.points) {
      const Eigen::Vector2d x = tr.scene.camera(Eigen::Vector3d(p.transform(z)));
      pred.emplace_back(x + Eigen::Vector2d(3 * g(rng), 2 * g(rng)), (Eigen::Matrix2d() << 9.0, 1.0, 1.0, 4.0).finished());
    }
    tr.regions.push_back(KeypointCalibrator<MahalanobisScore>::regions(pred, 3.0));
    tr.predictions.push_back(std::move(pred));
    tr.truths.push_back(p);
  }
  return tr;
}

void BM_DeterministicRegion_FromPose(benchmark::State& state) {
  const Track tr = make_track(static_cast<int>(state.range(0)));
  DeterministicPoseRegion<EulerZYX, HuberLoss> est(tr.scene.camera, tr.scene.points);
  const std::size_t F = tr.truths.size();
  Pose<double> previous = tr.truths[F - 1];  // as if the last frame had been tracked
  std::size_t f = 0;
  int ok = 0, runs = 0;
  double start_offset_deg = 0.0;
  for (auto _ : state) {
    const auto& r = est.estimate(tr.predictions[f], tr.regions[f], &previous);
    benchmark::DoNotOptimize(r.region.rotation.shape.data());
    if (r.ok()) {
      ++ok;
      start_offset_deg += so3_log(Eigen::Matrix3d(r.pose().R * previous.R.transpose())).norm() * 57.29577951308232;
      previous = r.pose();
    } else {
      previous = tr.truths[f];  // a tracker would re-initialise; keep the next start near its frame
    }
    f = (f + 1) % F;
    ++runs;
  }
  state.counters["N"] = double(state.range(0));
  state.counters["success"] = runs > 0 ? double(ok) / runs : 0.0;
  state.counters["start_offset_deg"] = ok > 0 ? start_offset_deg / ok : 0.0;  // how far each solve started
}
BENCHMARK(BM_DeterministicRegion_FromPose)->Arg(9)->Arg(64)->Unit(benchmark::kMicrosecond);

#ifdef CONFORMAL_POSE_HAVE_OPENCV
void opencv_solve(benchmark::State& state, int flags) {
  const Scene s = make_scene(static_cast<int>(state.range(0)));
  std::vector<cv::Point3d> obj;
  std::vector<cv::Point2d> img;
  for (std::size_t n = 0; n < s.points.size(); ++n) {
    obj.emplace_back(s.points[n].x(), s.points[n].y(), s.points[n].z());
    img.emplace_back(s.predictions[n].mean().x(), s.predictions[n].mean().y());
  }
  const cv::Matx33d K(572.4114, 0, 325.2611, 0, 573.57043, 242.04899, 0, 0, 1);
  int ok = 0, runs = 0;
  for (auto _ : state) {
    cv::Mat rvec, tvec;
    ok += cv::solvePnP(obj, img, K, cv::noArray(), rvec, tvec, false, flags);
    benchmark::DoNotOptimize(tvec.data);
    ++runs;
  }
  state.counters["N"] = double(state.range(0));
  state.counters["success"] = double(ok) / runs;
}
void BM_OpenCV_SolvePnP_SQPNP(benchmark::State& state) { opencv_solve(state, cv::SOLVEPNP_SQPNP); }
void BM_OpenCV_SolvePnP_ITERATIVE(benchmark::State& state) { opencv_solve(state, cv::SOLVEPNP_ITERATIVE); }
void BM_OpenCV_SolvePnP_EPNP(benchmark::State& state) { opencv_solve(state, cv::SOLVEPNP_EPNP); }
BENCHMARK(BM_OpenCV_SolvePnP_SQPNP)->Arg(4)->Arg(9)->Arg(16)->Arg(64)->Arg(256)->Arg(1024)->Arg(4096)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_OpenCV_SolvePnP_ITERATIVE)->Arg(9)->Arg(64)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_OpenCV_SolvePnP_EPNP)->Arg(9)->Unit(benchmark::kMicrosecond);
#endif

}  // namespace

BENCHMARK_MAIN();
