// The per-keypoint stages of the region at dense N, each timed and set against its operation
// count, in one run: the built-in objective's linearization (one LM pass) by Hessian kind, in
// double and in the single precision the refiner uses far from the minimum (the same operations,
// those of the derivatives on float packets: of four with SSE2, of eight with AVX), the IFT's
// J = -H_yy^-1 H_yx, and the covariance sum_n H_yx,n S_n H_yx,n^T. Counters:
// ns_per_keypoint, ops_per_keypoint (floating-point operations of one keypoint) and
// Gops_per_s (their rate). For the linearization the operations are counted, not estimated: the
// kernel's own template body (objective/pinhole_objective.hpp) runs once on a counting scalar.
// The other two are written out below from their loops.
#include <benchmark/benchmark.h>

#include <cmath>
#include <random>
#include <vector>

#include "conformal_pose/calibration/keypoint_calibrator.hpp"
#include "conformal_pose/ift/ift.hpp"
#include "conformal_pose/objective/pinhole_objective.hpp"
#include "conformal_pose/pnp/refine.hpp"
#include "conformal_pose/propagation/pose_covariance.hpp"

namespace cp = conformal_pose;

namespace opcount {

/// Operations of one evaluation, by kind.
struct Ops {
  long add = 0, mul = 0, div = 0, sqrt = 0, abs = 0, neg = 0, select = 0;
  long total() const { return add + mul + div + sqrt + abs + neg + select; }
};
Ops ops;

/// A double that counts what is done with it (the kernel is a template on its scalar).
struct F {
  double v;
  F(double x = 0.0) : v(x) {}  // NOLINT: implicit, like the double it stands for
};
inline F operator+(F a, F b) { ++ops.add; return a.v + b.v; }
inline F operator-(F a, F b) { ++ops.add; return a.v - b.v; }
inline F operator*(F a, F b) { ++ops.mul; return a.v * b.v; }
inline F operator-(F a) { ++ops.neg; return -a.v; }
inline F& operator+=(F& a, F b) { ++ops.add; a.v += b.v; return a; }
inline F& operator-=(F& a, F b) { ++ops.add; a.v -= b.v; return a; }
inline F operator*(double a, F b) { ++ops.mul; return a * b.v; }
inline F operator*(F a, double b) { ++ops.mul; return a.v * b; }
inline F operator+(F a, double b) { ++ops.add; return a.v + b; }
inline F operator-(F a, double b) { ++ops.add; return a.v - b; }
// Found by argument-dependent lookup from the kernel's lane helpers.
inline F lane_abs(F a) { ++ops.abs; return std::abs(a.v); }
inline F lane_inverse(F a) { ++ops.div; return 1.0 / a.v; }
inline F lane_if_negative(F c, F a, F b) { ++ops.select; return c.v < 0.0 ? a : b; }

/// One term of the built-in kernel of kind K as the blocked loader runs it: rotation, depth, then
/// pinhole_term (projection, residual, loss, term_derivatives). The Huber loss's evaluate4 works
/// on Eigen packets only; its operations per lane are added by hand: one compare, one square root,
/// s * 0.5, (e - delta / 2) * delta, 2 e, delta / (2 e), 4 s e, -delta / (4 s e): 6 multiplications
/// or additions, 2 divisions, and 3 selects (plus the compare, counted as a select).
template <cp::HessianKind K>
Ops kernel_ops() {
  ops = Ops{};
  const cp::Pose<double> pose{cp::so3_exp(Eigen::Vector3d(0.4, -0.3, 0.2)), Eigen::Vector3d(0.05, -0.03, 1.0)};
  F q0, q1, q2;
  cp::detail::rotate_point(pose.R, F(0.01), F(-0.02), F(0.03), q0, q1, q2);
  const F Z = q2 + pose.t(2);
  cp::detail::TermSums<F> sums;
  F h[12];
  const cp::HuberLoss huber(1.345);
  cp::detail::pinhole_term<K>(
      q0, q1, q2, Z, pose.t, F(320.0), F(240.0), F(0.11), F(0.01), F(0.25), F(572.4), F(573.6), F(0.0), F(325.3),
      F(242.0),
      [&](const F& s, F& rho, F& d1, F& d2) {
        ops.sqrt += 1;
        ops.div += 2;
        ops.mul += 5;
        ops.add += 1;
        ops.select += 4;
        rho = huber(s.v);
        d1 = huber.d1(s.v);
        d2 = huber.d2(s.v);
      },
      sums, h);
  return ops;
}

}  // namespace opcount

namespace {

// The scene of bench_region: a 20 cm object 1 m away, 3 px anisotropic noise, Mahalanobis regions.
struct Scene {
  cp::PinholeCamera<double> camera{572.4114, 573.57043, 325.2611, 242.04899};  // LINEMOD
  std::vector<Eigen::Vector3d> points;
  cp::KeypointPrediction<double> predictions;
  cp::KeypointRegions<double> regions;
  cp::Pose<double> pose;  // the refined pose
  cp::IftResult ift;      // its IFT (H_yx, H_inv)
};

cp::PinholeObjective<cp::HuberLoss> make_objective(const Scene& s) {
  cp::PinholeObjective<cp::HuberLoss> objective(s.camera, s.points, cp::HuberLoss(1.345));
  for (std::size_t n = 0; n < s.points.size(); ++n)
    objective.observe(n, s.predictions[n].mean(), s.predictions[n].cov().inverse());
  return objective;
}

Scene make_scene(int N) {
  std::mt19937_64 rng(1000 + N);
  std::uniform_real_distribution<double> u(-0.1, 0.1);
  std::normal_distribution<double> g(0.0, 1.0);
  Scene s;
  const cp::Pose<double> truth{cp::so3_exp(Eigen::Vector3d(0.4, -0.3, 0.2)), Eigen::Vector3d(0.05, -0.03, 1.0)};
  for (int n = 0; n < N; ++n) {
    s.points.emplace_back(u(rng), u(rng), u(rng));
    const Eigen::Vector2d x = s.camera(Eigen::Vector3d(truth.transform(s.points.back())));
    const Eigen::Matrix2d cov = (Eigen::Matrix2d() << 9.0, 1.0, 1.0, 4.0).finished();
    s.predictions.emplace_back(x + Eigen::Vector2d(3 * g(rng), 2 * g(rng)), cov);
  }
  s.regions = cp::KeypointCalibrator<cp::MahalanobisScore>::regions(s.predictions, 3.0);
  cp::PinholeObjective<cp::HuberLoss> objective = make_objective(s);
  const auto refined = cp::refine_pose(objective, truth);
  s.pose = refined.pose;
  cp::IftOptions no_j;
  no_j.jacobian = false;
  if (refined.ok()) cp::ift_jacobian(objective, s.pose, s.ift, no_j);  // otherwise s.ift stays NotRun
  return s;
}

void set_counters(benchmark::State& state, double ops_per_keypoint) {
  const double N = static_cast<double>(state.range(0));
  state.counters["N"] = N;
  state.counters["ns_per_keypoint"] =
      benchmark::Counter(N, benchmark::Counter::kIsIterationInvariantRate | benchmark::Counter::kInvert);
  state.counters["ops_per_keypoint"] = ops_per_keypoint;
  state.counters["Gops_per_s"] = benchmark::Counter(N * ops_per_keypoint * 1e-9, benchmark::Counter::kIsIterationInvariantRate);
}

// Single: the single-precision linearization the refiner asks for far from the minimum
// (Linearization::allow_single_precision; four float lanes with SSE2, eight with AVX).
// SingleHessian: the same with the gradient in double (allow_single_precision_hessian), for the
// refiner's steps that cannot yet reach the gradient test.
enum Precision { Double, Single, SingleHessian };
// The second argument, avx2, picks the kernel (core/kernel_isa.hpp): 0 the build's own (Baseline; SSE2
// in a default build), 1 its AVX2 copy, which a default GCC build carries and runs on CPUs that
// have AVX2 (skipped where there is none: this build's flags have AVX2 already, or the CPU lacks it).
template <cp::HessianKind K, bool kWithHyx, int kPrecision = Double>
void BM_Linearize(benchmark::State& state) {
  const Scene s = make_scene(static_cast<int>(state.range(0)));
  const cp::PinholeObjective<cp::HuberLoss> objective = make_objective(s);
  const cp::KernelIsa isa = state.range(1) ? cp::KernelIsa::Avx2 : cp::KernelIsa::Baseline;
  const cp::KernelIsa old = cp::limit_kernel_isa(isa);
  if (cp::kernel_isa() != isa) {
    cp::limit_kernel_isa(old);
    return state.SkipWithError("no AVX2 kernel to choose in this build or on this CPU");
  }
  cp::Linearization lin;
  bool ok = true;
  for (auto _ : state) {
    lin.with_H_yx = kWithHyx;  // a single-precision linearization clears it
    lin.allow_single_precision = kPrecision == Single;
    lin.allow_single_precision_hessian = kPrecision == SingleHessian;
    ok = objective.linearize(s.pose, K, lin) && ok;
    benchmark::DoNotOptimize(lin.H_yy.data());
  }
  cp::limit_kernel_isa(old);
  if (!ok || !s.ift.ok()) state.SkipWithError("the scene's refinement, IFT or linearization failed");
  if (lin.single_precision != (kPrecision == Single) || lin.single_precision_hessian != (kPrecision == SingleHessian))
    state.SkipWithError("the linearization was not made in the precision asked for");
  set_counters(state, static_cast<double>(opcount::kernel_ops<K>().total()));
  // The 12 H_yx entries per keypoint are stores, not operations.
}

// J = -H_inv H_yx, two columns per keypoint: 12 entries, each a 6-term dot product (6
// multiplications, 5 additions): 132 operations.
void BM_FormJacobian(benchmark::State& state) {
  Scene s = make_scene(static_cast<int>(state.range(0)));
  if (!s.ift.ok()) return state.SkipWithError("the scene's IFT failed");
  for (auto _ : state) {
    s.ift.jacobian_formed = false;
    benchmark::DoNotOptimize(s.ift.form_jacobian().data());
  }
  set_counters(state, 132.0);
}

// sum_n H_yx,n S_n H_yx,n^T (pose_covariance.hpp, Eigen's fixed-size products): u = H_yx,n S_n
// (12 entries of 2 multiplications and 1 addition: 36), u H_yx,n^T (36 entries of 2 and 1: 108),
// added to the sum (36): 180 operations. (The lower triangle alone would be 122, but written out
// in scalars it ran slower than Eigen's packets of the whole: 12.2 against 10.5 ns per keypoint.)
void BM_PropagateCovariance(benchmark::State& state) {
  const Scene s = make_scene(static_cast<int>(state.range(0)));
  if (!s.ift.ok()) return state.SkipWithError("the scene's IFT failed");
  for (auto _ : state) {
    const cp::Matrix6d S = cp::propagate_covariance(s.ift.H_yx, s.regions);
    benchmark::DoNotOptimize(S.data());
  }
  set_counters(state, 180.0);
}

}  // namespace

#define KERNEL_ARGS ArgsProduct({{256, 1024}, {0, 1}})->ArgNames({"N", "avx2"})->Unit(benchmark::kMicrosecond)
BENCHMARK_TEMPLATE(BM_Linearize, cp::HessianKind::Exact, true)->KERNEL_ARGS;
BENCHMARK_TEMPLATE(BM_Linearize, cp::HessianKind::Exact, false)->KERNEL_ARGS;
BENCHMARK_TEMPLATE(BM_Linearize, cp::HessianKind::RobustGaussNewton, false)->KERNEL_ARGS;
BENCHMARK_TEMPLATE(BM_Linearize, cp::HessianKind::Exact, false, Single)->KERNEL_ARGS;
BENCHMARK_TEMPLATE(BM_Linearize, cp::HessianKind::Exact, false, SingleHessian)->KERNEL_ARGS;
BENCHMARK_TEMPLATE(BM_Linearize, cp::HessianKind::RobustGaussNewton, false, Single)->KERNEL_ARGS;
BENCHMARK(BM_FormJacobian)->Arg(256)->Arg(1024)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_PropagateCovariance)->Arg(256)->Arg(1024)->Unit(benchmark::kMicrosecond);

BENCHMARK_MAIN();
