// The deterministic pose region against the sampling baselines on the same instance (docs/design.md 5):
// RANSAG with and without its hulls, Monte-Carlo propagation, OpenCV's solvePnP (pose only).
//
// Scenes:
//  - the real duck instance (primary names, BM_DeterministicRegion, BM_Ransag/TRIALS, ...): the
//    nine conformal keypoint balls of Yang & Pavone's detector on one LM-O test image (object 9,
//    duck, epsilon 0.1), read from the repository's data/lmo_duck_purse_instance.json (sources in
//    data/README.md);
//  - a fixed synthetic N = 9 scene (names BM_Synthetic9_*): 9 points of a 0.1 m cube at 1 m,
//    3 px balls around noisy projections, seed 2025.
// Run: bench_sampling --benchmark_format=json > sampling.json; python3 bench/report.py sampling.json
#include <array>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <random>
#include <string>
#include <vector>

#include <benchmark/benchmark.h>

#include <Eigen/Geometry>
#include <nlohmann/json.hpp>

#include "conformal_pose/baselines/monte_carlo.hpp"
#include "conformal_pose/baselines/ransag.hpp"
#include "conformal_pose/evaluation/geometry_data.hpp"
#include "conformal_pose/pipeline/deterministic_region.hpp"

#ifdef CONFORMAL_POSE_HAVE_OPENCV
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>
#endif

namespace cp = conformal_pose;

namespace {

struct Instance {
  cp::PinholeCamera<double> camera;
  std::vector<Eigen::Vector3d> points;
  cp::KeypointRegions<double> balls;
};

Instance duck_instance() {
  const std::string path = std::string(CONFORMAL_POSE_DATA_DIR) + "/lmo_duck_purse_instance.json";
  std::ifstream f(path);
  if (!f) {
    std::fprintf(stderr, "bench_sampling: cannot read %s (the repository's data/)\n", path.c_str());
    std::exit(2);
  }
  const nlohmann::json d = nlohmann::json::parse(f);
  Instance in;
  Eigen::Matrix3d K;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) K(r, c) = d["camera_K"][r][c].get<double>();
  in.camera = cp::PinholeCamera<double>(K);
  for (const auto& p : d["keypoints_3d_m"]) in.points.emplace_back(p[0].get<double>(), p[1].get<double>(), p[2].get<double>());
  for (const auto& b : d["keypoint_balls"])
    in.balls.push_back(cp::KeypointRegion<double>::ball(
        Eigen::Vector2d(b["center_px"][0].get<double>(), b["center_px"][1].get<double>()), b["radius_px"].get<double>()));
  return in;
}

Instance synthetic9_instance() {
  Instance in;
  in.camera = cp::evaluation::linemod_camera();
  std::mt19937_64 rng(2025);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::normal_distribution<double> g(0.0, 1.0);
  const Eigen::Matrix3d R = Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();
  const Eigen::Vector3d t(0.05, -0.04, 1.0);
  for (int n = 0; n < 9; ++n) {
    const Eigen::Vector3d p(0.1 * u(rng), 0.1 * u(rng), 0.1 * u(rng));
    in.points.push_back(p);
    const Eigen::Vector2d x = in.camera(Eigen::Vector3d(R * p + t)) + Eigen::Vector2d(g(rng), g(rng));
    in.balls.push_back(cp::KeypointRegion<double>::ball(x, 3.0));
  }
  return in;
}

const Instance& instance(int scene) {
  static const Instance duck = duck_instance();
  static const Instance synth = synthetic9_instance();
  return scene == 0 ? duck : synth;
}

/// The deterministic estimate Monte-Carlo is centred on; false when the pipeline failed (then
/// r.pose() is no estimate of this instance, and a benchmark about it must not run).
bool deterministic_pose(const Instance& in, cp::Pose<double>& out) {
  cp::DeterministicPoseRegion<cp::EulerZYX, cp::HuberLoss> est(in.camera, in.points);
  const auto& r = est.estimate(in.balls);
  if (!r.ok()) return false;
  out = r.pose();
  return true;
}

void BM_DeterministicRegion(benchmark::State& state, int scene) {
  const Instance& in = instance(scene);
  cp::DeterministicPoseRegion<cp::EulerZYX, cp::HuberLoss> est(in.camera, in.points);
  int ok = 0, runs = 0;
  for (auto _ : state) {
    const auto& r = est.estimate(in.balls);
    benchmark::DoNotOptimize(r.region.covariance.data());
    ok += r.ok();
    ++runs;
  }
  state.counters["N"] = static_cast<double>(in.points.size());
  state.counters["success"] = runs ? static_cast<double>(ok) / runs : 0.0;
}

void BM_Ransag(benchmark::State& state, int scene, bool hulls) {
  const Instance& in = instance(scene);
  cp::RansagOptions o;
  o.trials = static_cast<std::size_t>(state.range(0));
  o.seed = 1;
  o.keep_samples = hulls;
  std::size_t valid = 0;
  double vol = 0.0;
  for (auto _ : state) {
    const cp::RansagResult r = cp::ransag(in.camera, in.points, in.balls, o);
    valid = r.valid;
    if (hulls) {
      const cp::RansagRegion reg = cp::ransag_region(r);
      vol = reg.rotation_volume_deg3().value_or(0.0);
      benchmark::DoNotOptimize(vol);
    }
    benchmark::DoNotOptimize(r.average.t.data());
  }
  state.counters["trials"] = static_cast<double>(o.trials);
  state.counters["valid"] = static_cast<double>(valid);
  if (hulls) state.counters["V_R_deg3"] = vol;
}

void BM_MonteCarlo(benchmark::State& state, int scene) {
  const Instance& in = instance(scene);
  cp::Pose<double> nominal;
  if (!deterministic_pose(in, nominal)) {
    state.SkipWithError("the deterministic estimate (Monte-Carlo's nominal pose) failed on this scene");
    return;
  }
  cp::MonteCarloOptions o;
  o.draws = static_cast<std::size_t>(state.range(0));
  o.seed = 1;
  std::size_t failed = 0;
  for (auto _ : state) {
    const cp::MonteCarloResult r = cp::monte_carlo_pose(in.camera, in.points, in.balls, nominal, o, cp::HuberLoss{});
    failed = r.failed;
    benchmark::DoNotOptimize(r.tangent.covariance.data());
  }
  state.counters["draws"] = static_cast<double>(o.draws);
  state.counters["failed"] = static_cast<double>(failed);
}

// Lambda Twist on one of RANSAG's triples (the duck balls' centres): the inner loop's floor.
void BM_P3P_InRansag(benchmark::State& state) {
  const Instance& in = instance(0);
  std::array<Eigen::Vector3d, 3> bearings, pts;
  for (std::size_t a = 0; a < 3; ++a) {
    const Eigen::Vector2d xy = in.camera.unproject(in.balls[a].center());
    bearings[a] = Eigen::Vector3d(xy(0), xy(1), 1.0);
    pts[a] = in.points[a];
  }
  std::array<cp::Pose<double>, 4> sols;
  std::size_t total = 0, iters = 0;
  for (auto _ : state) {
    const int n = cp::solve_p3p(bearings, pts, sols);
    benchmark::DoNotOptimize(sols[0].t.data());
    total += static_cast<std::size_t>(n);
    ++iters;
  }
  state.counters["solutions"] = iters ? static_cast<double>(total) / static_cast<double>(iters) : 0.0;
}

#ifdef CONFORMAL_POSE_HAVE_OPENCV
void BM_OpenCV(benchmark::State& state, int scene, int flag) {
  const Instance& in = instance(scene);
  std::vector<cv::Point3d> obj;
  std::vector<cv::Point2d> img;
  for (std::size_t n = 0; n < in.points.size(); ++n) {
    obj.emplace_back(in.points[n](0), in.points[n](1), in.points[n](2));
    img.emplace_back(in.balls[n].center()(0), in.balls[n].center()(1));
  }
  const Eigen::Matrix3d K = in.camera.K();
  const cv::Matx33d Kc(K(0, 0), K(0, 1), K(0, 2), K(1, 0), K(1, 1), K(1, 2), K(2, 0), K(2, 1), K(2, 2));
  cv::Mat rvec, tvec;
  int ok = 0, runs = 0;
  for (auto _ : state) {
    ok += cv::solvePnP(obj, img, Kc, cv::noArray(), rvec, tvec, false, flag);
    ++runs;
    benchmark::DoNotOptimize(tvec.data);
  }
  state.counters["N"] = static_cast<double>(in.points.size());
  state.counters["success"] = runs ? static_cast<double>(ok) / runs : 0.0;
}
#endif

void register_all() {
  using benchmark::kMicrosecond;
  using benchmark::kMillisecond;
  const struct {
    int scene;
    const char* prefix;
  } scenes[] = {{0, "BM_"}, {1, "BM_Synthetic9_"}};
  for (const auto& sc : scenes) {
    const std::string p = sc.prefix;
    const int s = sc.scene;
    benchmark::RegisterBenchmark((p + "DeterministicRegion").c_str(), BM_DeterministicRegion, s)->Unit(kMicrosecond);
    auto* with = benchmark::RegisterBenchmark((p + "Ransag").c_str(), BM_Ransag, s, true)->Unit(kMillisecond);
    auto* without = benchmark::RegisterBenchmark((p + "RansagNoHull").c_str(), BM_Ransag, s, false)->Unit(kMillisecond);
    auto* mc = benchmark::RegisterBenchmark((p + "MonteCarlo").c_str(), BM_MonteCarlo, s)->Unit(kMillisecond);
    if (s == 0) {
      with->Arg(500)->Arg(5000)->Arg(50000);
      without->Arg(500)->Arg(5000)->Arg(50000);
      mc->Arg(100)->Arg(1000);
    } else {
      with->Arg(5000);
      without->Arg(5000);
      mc->Arg(1000);
    }
#ifdef CONFORMAL_POSE_HAVE_OPENCV
    benchmark::RegisterBenchmark((p + "OpenCV_SolvePnP_SQPNP").c_str(), BM_OpenCV, s, int(cv::SOLVEPNP_SQPNP))
        ->Unit(kMicrosecond);
    benchmark::RegisterBenchmark((p + "OpenCV_SolvePnP_ITERATIVE").c_str(), BM_OpenCV, s, int(cv::SOLVEPNP_ITERATIVE))
        ->Unit(kMicrosecond);
#endif
  }
  benchmark::RegisterBenchmark("BM_P3P_InRansag", BM_P3P_InRansag)->Unit(kMicrosecond);
}

}  // namespace

int main(int argc, char** argv) {
  register_all();
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
