// Projection functors over a batch of camera-frame points: pinhole, radial-tangential, and the
// pinhole Jacobian in closed form versus forward-mode autodiff (what the IFT fast and generic paths pay).
#include <random>
#include <vector>

#include <Eigen/Core>
#include <benchmark/benchmark.h>
#include <unsupported/Eigen/AutoDiff>

#include "conformal_pose/camera/pinhole.hpp"
#include "conformal_pose/camera/radial_tangential.hpp"

namespace cp = conformal_pose;

namespace {

constexpr int kPoints = 1024;

const std::vector<Eigen::Vector3d>& points() {
  static const std::vector<Eigen::Vector3d> pts = [] {
    std::mt19937_64 rng(20250101);  // fixed seed
    std::uniform_real_distribution<double> u(-0.6, 0.6), z(0.5, 2.0);
    std::vector<Eigen::Vector3d> v;
    v.reserve(kPoints);
    for (int i = 0; i < kPoints; ++i) {
      const double d = z(rng);
      v.emplace_back(u(rng) * d, u(rng) * d, d);
    }
    return v;
  }();
  return pts;
}

// The LINEMOD camera (BOP LM-O camera.json) and a typical 5-coefficient lens.
cp::PinholeCamera<double> pinhole() { return cp::PinholeCamera<double>(572.4114, 573.57043, 325.2611, 242.04899); }
cp::RadialTangentialCamera<double> radial_tangential() {
  cp::RadialTangentialCamera<double>::Coefficients d;
  d << -0.28, 0.07, 1.2e-3, -6e-4, 0.02;
  return cp::RadialTangentialCamera<double>(pinhole(), d);
}

void set_counters(benchmark::State& state) {
  state.counters["points"] = kPoints;
  state.SetItemsProcessed(static_cast<int64_t>(state.iterations()) * kPoints);
}

template <class Camera>
void project(benchmark::State& state, const Camera& cam) {
  const auto& pts = points();
  for (auto _ : state) {
    for (const Eigen::Vector3d& p : pts) {
      Eigen::Vector2d uv = cam(p);
      benchmark::DoNotOptimize(uv);
    }
  }
  set_counters(state);
}

template <class Camera>
void project_jacobian(benchmark::State& state, const Camera& cam) {
  const auto& pts = points();
  for (auto _ : state) {
    for (const Eigen::Vector3d& p : pts) {
      Eigen::Vector2d uv = cam(p);
      Eigen::Matrix<double, 2, 3> J = cam.jacobian(p);
      benchmark::DoNotOptimize(uv);
      benchmark::DoNotOptimize(J);
    }
  }
  set_counters(state);
}

template <class Camera>
void project_autodiff(benchmark::State& state, const Camera& cam) {
  using AD = Eigen::AutoDiffScalar<Eigen::Matrix<double, 3, 1>>;
  const auto& pts = points();
  for (auto _ : state) {
    for (const Eigen::Vector3d& p : pts) {
      Eigen::Matrix<AD, 3, 1> pa;
      for (int i = 0; i < 3; ++i) pa(i) = AD(p(i), 3, i);
      const Eigen::Matrix<AD, 2, 1> uv = cam(pa);
      Eigen::Vector2d value(uv(0).value(), uv(1).value());
      Eigen::Matrix<double, 2, 3> J;
      J.row(0) = uv(0).derivatives().transpose();
      J.row(1) = uv(1).derivatives().transpose();
      benchmark::DoNotOptimize(value);
      benchmark::DoNotOptimize(J);
    }
  }
  set_counters(state);
}

void BM_Project_Pinhole(benchmark::State& state) { project(state, pinhole()); }
void BM_Project_RadialTangential(benchmark::State& state) { project(state, radial_tangential()); }
void BM_Project_Pinhole_Jacobian(benchmark::State& state) { project_jacobian(state, pinhole()); }
void BM_Project_Pinhole_Autodiff(benchmark::State& state) { project_autodiff(state, pinhole()); }
void BM_Project_RadialTangential_Jacobian(benchmark::State& state) { project_jacobian(state, radial_tangential()); }
void BM_Project_RadialTangential_Autodiff(benchmark::State& state) { project_autodiff(state, radial_tangential()); }

}  // namespace

BENCHMARK(BM_Project_Pinhole);
BENCHMARK(BM_Project_RadialTangential);
BENCHMARK(BM_Project_Pinhole_Jacobian);
BENCHMARK(BM_Project_Pinhole_Autodiff);
BENCHMARK(BM_Project_RadialTangential_Jacobian);
BENCHMARK(BM_Project_RadialTangential_Autodiff);

BENCHMARK_MAIN();
