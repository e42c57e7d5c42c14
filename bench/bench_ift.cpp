// IFT Jacobian (fast closed form, Gauss-Newton, nested autodiff, dynamic autodiff) and LM
// refinement, one fixed synthetic scene per N: LINEMOD camera, object ~1 m away, points in a
// 20 cm cube, anisotropic predicted std ~2 px, actual errors 1.5x, weighted Huber (delta 1.345).
#include <cmath>
#include <random>
#include <string>
#include <vector>

#include <benchmark/benchmark.h>

#include "conformal_pose/ift/ift.hpp"
#include "conformal_pose/ift/ift_dynamic.hpp"
#include "conformal_pose/rotation/tangent_chart.hpp"
#include "conformal_pose/pnp/refine.hpp"

namespace cp = conformal_pose;

namespace {

using Term = cp::ReprojectionTerm<cp::PinholeCamera<double>, cp::HuberLoss>;

struct BenchScene {
  std::vector<Term> terms;
  std::vector<Eigen::Vector2d> keypoints;
  cp::Pose<double> truth, solution, start;
  bool solved = false;
};

BenchScene make_scene(int N) {
  std::mt19937_64 rng(0xC0FFEEull + static_cast<unsigned>(N));
  std::normal_distribution<double> n01(0.0, 1.0);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const cp::PinholeCamera<double> cam(572.4114, 573.57043, 325.2611, 242.04899);  // LINEMOD
  BenchScene s;
  s.truth.R = cp::so3_exp(Eigen::Vector3d(0.4, -0.3, 0.8));
  s.truth.t = Eigen::Vector3d(0.03, -0.02, 1.0);
  for (int n = 0; n < N; ++n) {
    Term t;
    t.z = Eigen::Vector3d(0.1 * u(rng), 0.1 * u(rng), 0.1 * u(rng));
    t.camera = cam;
    t.loss = cp::HuberLoss(1.345);
    const double s1 = 2.0 * std::exp(0.3 * n01(rng)), s2 = 2.0 * std::exp(0.3 * n01(rng));
    t.W = Eigen::Vector2d(1.0 / (s1 * s1), 1.0 / (s2 * s2)).asDiagonal();
    s.terms.push_back(t);
    const Eigen::Vector2d x = cam(Eigen::Vector3d(s.truth.transform(t.z)));
    s.keypoints.push_back(x + 1.5 * Eigen::Vector2d(s1 * n01(rng), s2 * n01(rng)));
  }
  const auto res = cp::refine_pose(s.terms, s.keypoints, s.truth);
  s.solution = res.pose;
  s.solved = res.ok();
  // A "good start" as EPnP would give it: ~0.6 deg and 5 mm off.
  cp::Vector6d dy;
  dy << 0.006, -0.004, 0.008, 0.003, -0.002, 0.004;
  s.start = cp::tangent_retract(s.solution, dy);
  return s;
}

const BenchScene& scene(int N) {
  static std::vector<std::pair<int, BenchScene>> cache;
  for (const auto& e : cache)
    if (e.first == N) return e.second;
  cache.emplace_back(N, make_scene(N));
  return cache.back().second;
}

/// The scene, or nullptr after SkipWithError when its refinement failed: every benchmark below is
/// about the solution (the IFT at it) or a start derived from it, so an unsolved scene would
/// time the failure path and report it as the operation.
const BenchScene* solved_scene(benchmark::State& state, int N) {
  const BenchScene& s = scene(N);
  if (!s.solved) {
    state.SkipWithError(("refine_pose failed on the N = " + std::to_string(N) + " scene").c_str());
    return nullptr;
  }
  return &s;
}

void counters(benchmark::State& state, int N, double successes, double runs) {
  state.counters["N"] = N;
  state.counters["success"] = runs > 0 ? successes / runs : 0.0;
}

void BM_IFT_Fast(benchmark::State& state) {
  const int N = static_cast<int>(state.range(0));
  const BenchScene* sp = solved_scene(state, N);
  if (sp == nullptr) return;
  const auto& s = *sp;
  cp::IftResult out;
  double ok = 0, runs = 0;
  for (auto _ : state) {
    cp::ift_jacobian_fast(s.terms, s.keypoints, s.solution, out);
    benchmark::DoNotOptimize(out.J_pose_keypoints.data());
    ok += out.ok();
    ++runs;
  }
  counters(state, N, ok, runs);
}

void BM_IFT_Fast_GaussNewton(benchmark::State& state) {
  const int N = static_cast<int>(state.range(0));
  const BenchScene* sp = solved_scene(state, N);
  if (sp == nullptr) return;
  const auto& s = *sp;
  cp::IftResult out;
  double ok = 0, runs = 0;
  for (auto _ : state) {
    cp::ift_jacobian_fast(s.terms, s.keypoints, s.solution, out, {}, cp::HessianKind::GaussNewton);
    benchmark::DoNotOptimize(out.J_pose_keypoints.data());
    ok += out.ok();
    ++runs;
  }
  counters(state, N, ok, runs);
}

void BM_IFT_Autodiff(benchmark::State& state) {
  const int N = static_cast<int>(state.range(0));
  const BenchScene* sp = solved_scene(state, N);
  if (sp == nullptr) return;
  const auto& s = *sp;
  cp::IftResult out;
  double ok = 0, runs = 0;
  for (auto _ : state) {
    cp::ift_jacobian(s.terms, s.keypoints, s.solution, out);
    benchmark::DoNotOptimize(out.J_pose_keypoints.data());
    ok += out.ok();
    ++runs;
  }
  counters(state, N, ok, runs);
}

// The same cost written the plain way a user might: constants promoted with T(c), R * z.cast<T>(),
// T(1) / Z. The same cost up to rounding; shows what times_constant (core/scalar.hpp) and 1.0 / Z buy
// under nested autodiff.
struct PlainTerm {
  Term term;
  template <class T>
  T operator()(const Eigen::Matrix<T, 3, 3>& R, const Eigen::Matrix<T, 3, 1>& t, const Eigen::Matrix<T, 2, 1>& x) const {
    const Eigen::Matrix<T, 3, 1> p = R * term.z.template cast<T>() + t;
    const T iz = T(1) / p(2);
    const cp::PinholeCamera<double>& c = term.camera;
    const Eigen::Matrix<T, 2, 1> r(T(c.fx()) * p(0) * iz + T(c.skew()) * p(1) * iz + T(c.cx()) - x(0),
                                   T(c.fy()) * p(1) * iz + T(c.cy()) - x(1));
    const Eigen::Matrix<T, 2, 2> W = term.W.template cast<T>();
    return term.loss(T((r.transpose() * W * r)(0, 0)));
  }
};

void BM_IFT_Autodiff_PlainTerm(benchmark::State& state) {
  const int N = static_cast<int>(state.range(0));
  const BenchScene* sp = solved_scene(state, N);
  if (sp == nullptr) return;
  const auto& s = *sp;
  std::vector<PlainTerm> plain;
  for (const auto& t : s.terms) plain.push_back(PlainTerm{t});
  cp::IftResult out;
  double ok = 0, runs = 0;
  for (auto _ : state) {
    cp::ift_jacobian(plain, s.keypoints, s.solution, out);
    benchmark::DoNotOptimize(out.J_pose_keypoints.data());
    ok += out.ok();
    ++runs;
  }
  counters(state, N, ok, runs);
}

struct Whole {
  const std::vector<Term>* terms;
  template <class T>
  T operator()(const Eigen::Matrix<T, 3, 3>& R, const Eigen::Matrix<T, 3, 1>& t,
               const Eigen::Matrix<T, Eigen::Dynamic, 1>& x_all) const {
    T sum(0);
    for (std::size_t n = 0; n < terms->size(); ++n) {
      const Eigen::Matrix<T, 2, 1> x(x_all(static_cast<Eigen::Index>(2 * n)), x_all(static_cast<Eigen::Index>(2 * n + 1)));
      sum = sum + (*terms)[n](R, t, x);
    }
    return sum;
  }
};

void BM_IFT_Dynamic(benchmark::State& state) {
  const int N = static_cast<int>(state.range(0));
  const BenchScene* sp = solved_scene(state, N);
  if (sp == nullptr) return;
  const auto& s = *sp;
  cp::IftResult out;
  double ok = 0, runs = 0;
  for (auto _ : state) {
    cp::ift_jacobian_dynamic(Whole{&s.terms}, s.keypoints, s.solution, out);
    benchmark::DoNotOptimize(out.J_pose_keypoints.data());
    ok += out.ok();
    ++runs;
  }
  counters(state, N, ok, runs);
}

void BM_Refine_LM(benchmark::State& state) {
  const int N = static_cast<int>(state.range(0));
  const BenchScene* sp = solved_scene(state, N);
  if (sp == nullptr) return;
  const auto& s = *sp;
  double ok = 0, runs = 0, iters = 0;
  for (auto _ : state) {
    const auto res = cp::refine_pose(s.terms, s.keypoints, s.start);
    benchmark::DoNotOptimize(res.pose.t.data());
    ok += res.ok();
    iters += res.iterations;
    ++runs;
  }
  counters(state, N, ok, runs);
  state.counters["iterations"] = runs > 0 ? iters / runs : 0.0;
}

void BM_Refine_LM_Generic(benchmark::State& state) {
  const int N = static_cast<int>(state.range(0));
  const BenchScene* sp = solved_scene(state, N);
  if (sp == nullptr) return;
  const auto& s = *sp;
  double ok = 0, runs = 0;
  for (auto _ : state) {
    const auto res = cp::refine_pose_generic(s.terms, s.keypoints, s.start);
    benchmark::DoNotOptimize(res.pose.t.data());
    ok += res.ok();
    ++runs;
  }
  counters(state, N, ok, runs);
}

void sizes(benchmark::internal::Benchmark* b) {
  for (int N : {4, 8, 9, 11, 16, 32, 64, 128, 256}) b->Arg(N);
}

}  // namespace

BENCHMARK(BM_IFT_Fast)->Apply(sizes);
BENCHMARK(BM_IFT_Fast_GaussNewton)->Apply(sizes);
BENCHMARK(BM_IFT_Autodiff)->Apply(sizes);
BENCHMARK(BM_IFT_Autodiff_PlainTerm)->Arg(8)->Arg(9)->Arg(16);
BENCHMARK(BM_IFT_Dynamic)->Arg(4)->Arg(8)->Arg(16);
BENCHMARK(BM_Refine_LM)->Apply(sizes);
BENCHMARK(BM_Refine_LM_Generic)->Arg(8)->Arg(9)->Arg(16);

BENCHMARK_MAIN();
