// Benchmarks of the PnP initialisers: Lambda Twist P3P (pnp/p3p.hpp) and EPnP (pnp/epnp.hpp),
// each next to OpenCV's counterpart on the same fixed synthetic scene (LINEMOD camera, object
// points in a 0.2 m cube 1 m away, 1 px Gaussian pixel noise for EPnP, fixed seeds).
#include <array>
#include <random>
#include <vector>

#include <Eigen/Geometry>
#include <benchmark/benchmark.h>

#include "conformal_pose/pnp/epnp.hpp"
#include "conformal_pose/pnp/p3p.hpp"

#ifdef CONFORMAL_POSE_HAVE_OPENCV
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>
#endif

namespace cp = conformal_pose;

namespace {

const cp::PinholeCamera<double> kCamera(572.4114, 573.57043, 325.2611, 242.04899);

struct Scene {
  cp::Pose<double> pose;
  std::vector<Eigen::Vector3d> points;
  std::vector<Eigen::Vector2d> pixels;
};

Scene make_scene(int N, double noise_px, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::normal_distribution<double> g(0.0, 1.0);
  Scene s;
  Eigen::Vector4d q(g(rng), g(rng), g(rng), g(rng));
  q.normalize();
  s.pose.R = Eigen::Quaterniond(q(0), q(1), q(2), q(3)).toRotationMatrix();
  s.pose.t = Eigen::Vector3d(0.1 * u(rng), 0.1 * u(rng), 1.0);
  for (int n = 0; n < N; ++n) {
    const Eigen::Vector3d p(0.1 * u(rng), 0.1 * u(rng), 0.1 * u(rng));
    s.points.push_back(p);
    s.pixels.push_back(kCamera(Eigen::Vector3d(s.pose.transform(p))) + noise_px * Eigen::Vector2d(g(rng), g(rng)));
  }
  return s;
}

void set_per_keypoint_counters(benchmark::State& state, int N, double successes) {
  state.counters["N"] = N;
  // Seconds per keypoint (printed with an SI prefix, e.g. "250n" = 250 ns per keypoint).
  state.counters["time_per_keypoint"] =
      benchmark::Counter(static_cast<double>(state.iterations()) * N, benchmark::Counter::kIsRate | benchmark::Counter::kInvert);
  state.counters["success_rate"] = successes / static_cast<double>(state.iterations());
}

}  // namespace

static void BM_P3P(benchmark::State& state) {
  const Scene s = make_scene(3, 0.0, 7);
  std::array<Eigen::Vector3d, 3> rays, obj;
  for (std::size_t i = 0; i < 3; ++i) {
    const Eigen::Vector2d xy = kCamera.unproject(s.pixels[i]);
    rays[i] = Eigen::Vector3d(xy(0), xy(1), 1.0).normalized();
    obj[i] = s.points[i];
  }
  std::array<cp::Pose<double>, 4> sols;
  int n = 0;
  for (auto _ : state) {
    benchmark::DoNotOptimize(rays);
    n = cp::solve_p3p(rays, obj, sols);
    benchmark::DoNotOptimize(n);
    benchmark::DoNotOptimize(sols);
  }
  state.counters["solutions"] = n;
}
BENCHMARK(BM_P3P);

static void BM_P3P_Pixels(benchmark::State& state) {
  const Scene s = make_scene(3, 0.0, 7);
  const std::array<Eigen::Vector2d, 3> px{s.pixels[0], s.pixels[1], s.pixels[2]};
  const std::array<Eigen::Vector3d, 3> obj{s.points[0], s.points[1], s.points[2]};
  std::array<cp::Pose<double>, 4> sols;
  int n = 0;
  for (auto _ : state) {
    benchmark::DoNotOptimize(px);
    n = cp::solve_p3p(kCamera, px, obj, sols);
    benchmark::DoNotOptimize(sols);
  }
  state.counters["solutions"] = n;
}
BENCHMARK(BM_P3P_Pixels);

// Over many scenes (1024, cycled): the average over geometries rather than one branch pattern.
static void BM_P3P_RandomScenes(benchmark::State& state) {
  std::vector<std::array<Eigen::Vector3d, 3>> rays, obj;
  for (int k = 0; k < 1024; ++k) {
    const Scene s = make_scene(3, 0.0, 1000 + static_cast<std::uint64_t>(k));
    std::array<Eigen::Vector3d, 3> r, o;
    for (std::size_t i = 0; i < 3; ++i) {
      r[i] = s.pose.transform(s.points[i]).normalized();
      o[i] = s.points[i];
    }
    rays.push_back(r);
    obj.push_back(o);
  }
  std::array<cp::Pose<double>, 4> sols;
  std::size_t k = 0;
  double total = 0.0;
  for (auto _ : state) {
    const int n = cp::solve_p3p(rays[k], obj[k], sols);
    benchmark::DoNotOptimize(sols);
    total += n;
    k = (k + 1) & 1023;
  }
  state.counters["solutions"] = total / static_cast<double>(state.iterations());
}
BENCHMARK(BM_P3P_RandomScenes);

#ifdef CONFORMAL_POSE_HAVE_OPENCV
static cv::Mat opencv_K() {
  cv::Mat K(3, 3, CV_64F);
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) K.at<double>(r, c) = kCamera.K()(r, c);
  return K;
}

static void opencv_p3p(benchmark::State& state, int flag) {
  const Scene s = make_scene(3, 0.0, 7);
  std::vector<cv::Point3d> obj;
  std::vector<cv::Point2d> img;
  for (std::size_t i = 0; i < 3; ++i) {
    obj.emplace_back(s.points[i](0), s.points[i](1), s.points[i](2));
    img.emplace_back(s.pixels[i](0), s.pixels[i](1));
  }
  const cv::Mat K = opencv_K();
  std::vector<cv::Mat> rvecs, tvecs;
  int n = 0;
  for (auto _ : state) {
    n = cv::solveP3P(obj, img, K, cv::Mat(), rvecs, tvecs, flag);
    benchmark::DoNotOptimize(n);
    benchmark::DoNotOptimize(rvecs.data());
  }
  state.counters["solutions"] = n;
}
static void BM_OpenCV_P3P(benchmark::State& state) { opencv_p3p(state, cv::SOLVEPNP_P3P); }
static void BM_OpenCV_AP3P(benchmark::State& state) { opencv_p3p(state, cv::SOLVEPNP_AP3P); }
BENCHMARK(BM_OpenCV_P3P);
BENCHMARK(BM_OpenCV_AP3P);
#endif

#define CONFORMAL_POSE_PNP_SIZES Arg(4)->Arg(8)->Arg(9)->Arg(11)->Arg(16)->Arg(32)->Arg(64)->Arg(128)->Arg(256)

static void BM_EPnP(benchmark::State& state) {
  const int N = static_cast<int>(state.range(0));
  const Scene s = make_scene(N, 1.0, 100 + static_cast<std::uint64_t>(N));
  double ok = 0.0;
  for (auto _ : state) {
    const cp::EpnpResult<double> r = cp::epnp(kCamera, s.points, s.pixels);
    benchmark::DoNotOptimize(r);
    ok += r.ok() ? 1.0 : 0.0;
  }
  set_per_keypoint_counters(state, N, ok);
}
BENCHMARK(BM_EPnP)->CONFORMAL_POSE_PNP_SIZES;

// With per-point weights (the weighted-PnP initialiser's call).
static void BM_EPnP_Weighted(benchmark::State& state) {
  const int N = static_cast<int>(state.range(0));
  const Scene s = make_scene(N, 1.0, 100 + static_cast<std::uint64_t>(N));
  std::vector<double> w(static_cast<std::size_t>(N));
  for (int i = 0; i < N; ++i) w[static_cast<std::size_t>(i)] = 0.5 + 0.1 * (i % 7);
  double ok = 0.0;
  for (auto _ : state) {
    const cp::EpnpResult<double> r = cp::epnp(kCamera, s.points, s.pixels, &w);
    benchmark::DoNotOptimize(r);
    ok += r.ok() ? 1.0 : 0.0;
  }
  set_per_keypoint_counters(state, N, ok);
}
BENCHMARK(BM_EPnP_Weighted)->Arg(9)->Arg(64);

// Coplanar points (three control points).
static void BM_EPnP_Planar(benchmark::State& state) {
  const int N = static_cast<int>(state.range(0));
  Scene s = make_scene(N, 1.0, 200 + static_cast<std::uint64_t>(N));
  std::mt19937_64 rng(5);
  std::normal_distribution<double> g(0.0, 1.0);
  for (int i = 0; i < N; ++i) {
    Eigen::Vector3d& p = s.points[static_cast<std::size_t>(i)];
    p(2) = 0.0;
    s.pixels[static_cast<std::size_t>(i)] = kCamera(Eigen::Vector3d(s.pose.transform(p))) + Eigen::Vector2d(g(rng), g(rng));
  }
  double ok = 0.0;
  for (auto _ : state) {
    const cp::EpnpResult<double> r = cp::epnp(kCamera, s.points, s.pixels);
    benchmark::DoNotOptimize(r);
    ok += r.ok() && r.planar ? 1.0 : 0.0;
  }
  set_per_keypoint_counters(state, N, ok);
}
BENCHMARK(BM_EPnP_Planar)->Arg(9)->Arg(64);

#ifdef CONFORMAL_POSE_HAVE_OPENCV
static void BM_OpenCV_EPnP(benchmark::State& state) {
  const int N = static_cast<int>(state.range(0));
  const Scene s = make_scene(N, 1.0, 100 + static_cast<std::uint64_t>(N));
  std::vector<cv::Point3d> obj;
  std::vector<cv::Point2d> img;
  for (int i = 0; i < N; ++i) {
    const Eigen::Vector3d& p = s.points[static_cast<std::size_t>(i)];
    obj.emplace_back(p(0), p(1), p(2));
    img.emplace_back(s.pixels[static_cast<std::size_t>(i)](0), s.pixels[static_cast<std::size_t>(i)](1));
  }
  const cv::Mat K = opencv_K();
  cv::Mat rvec, tvec;
  double ok = 0.0;
  for (auto _ : state) {
    const bool r = cv::solvePnP(obj, img, K, cv::Mat(), rvec, tvec, false, cv::SOLVEPNP_EPNP);
    benchmark::DoNotOptimize(rvec.data);
    ok += r ? 1.0 : 0.0;
  }
  set_per_keypoint_counters(state, N, ok);
}
BENCHMARK(BM_OpenCV_EPnP)->CONFORMAL_POSE_PNP_SIZES;
#endif

BENCHMARK_MAIN();
