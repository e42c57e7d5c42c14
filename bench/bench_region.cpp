// The deterministic pose region end to end (EPnP + LM + IFT + Sigma_y + ellipsoids) against N, with
// OpenCV's solvePnP (pose only, no region) on the same scenes as the peer users know.
#include <benchmark/benchmark.h>

#include <random>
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
void BM_DeterministicRegion(benchmark::State& state) {
  const Scene s = make_scene(static_cast<int>(state.range(0)));
  DeterministicPoseRegion<Param, HuberLoss> est(s.camera, s.points);
  int ok = 0, runs = 0;
  for (auto _ : state) {
    const auto& r = est.estimate(s.predictions, s.regions);
    benchmark::DoNotOptimize(r.region.rotation.shape.data());
    ok += r.ok();
    ++runs;
  }
  state.counters["N"] = double(state.range(0));
  state.counters["success"] = double(ok) / runs;
  state.counters["ns_per_keypoint"] =
      benchmark::Counter(double(state.range(0)), benchmark::Counter::kIsIterationInvariantRate | benchmark::Counter::kInvert);
}
BENCHMARK_TEMPLATE(BM_DeterministicRegion, EulerZYX)
    ->Arg(4)->Arg(8)->Arg(9)->Arg(11)->Arg(16)->Arg(32)->Arg(64)->Arg(128)->Arg(256)->Unit(benchmark::kMicrosecond);
BENCHMARK_TEMPLATE(BM_DeterministicRegion, Tangent)->Arg(9)->Unit(benchmark::kMicrosecond);

// The same region from a given initial pose (tracking): LM + IFT + Sigma_y without EPnP.
void BM_DeterministicRegion_FromPose(benchmark::State& state) {
  const Scene s = make_scene(static_cast<int>(state.range(0)));
  DeterministicPoseRegion<EulerZYX, HuberLoss> est(s.camera, s.points);
  const Pose<double> start = est.estimate(s.predictions, s.regions).pose();
  for (auto _ : state) {
    const auto& r = est.estimate(s.predictions, s.regions, &start);
    benchmark::DoNotOptimize(r.region.rotation.shape.data());
  }
  state.counters["N"] = double(state.range(0));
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
BENCHMARK(BM_OpenCV_SolvePnP_SQPNP)->Arg(4)->Arg(9)->Arg(64)->Arg(256)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_OpenCV_SolvePnP_ITERATIVE)->Arg(9)->Arg(64)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_OpenCV_SolvePnP_EPNP)->Arg(9)->Unit(benchmark::kMicrosecond);
#endif

}  // namespace

BENCHMARK_MAIN();
