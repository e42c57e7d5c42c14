// Calibration cost: instance scores + O(n) rank selection, for 200 (LM-O split) and 12000 (SPEED) images.
#include <benchmark/benchmark.h>

#include <chrono>
#include <random>
#include <utility>
#include <vector>

#include "conformal_pose/calibration/conformal_quantile.hpp"
#include "conformal_pose/calibration/keypoint_calibrator.hpp"

using namespace conformal_pose;

namespace {
std::vector<CalibrationInstance<double>> make_set(std::size_t n, int keypoints = 9) {
  std::mt19937_64 rng(42);
  std::normal_distribution<double> g(0.0, 1.0);
  std::uniform_real_distribution<double> u(1.0, 4.0);
  std::vector<CalibrationInstance<double>> set(n);
  for (auto& inst : set) {
    for (int k = 0; k < keypoints; ++k) {
      const double a = u(rng), b = u(rng), c = 0.3 * a * b;
      const Eigen::Vector2d m(320 + 100 * g(rng), 240 + 100 * g(rng));
      inst.predictions.emplace_back(m, (Eigen::Matrix2d() << a * a, c, c, b * b).finished());
      inst.keypoints_gt.push_back(m + Eigen::Vector2d(a * g(rng), b * g(rng)));
    }
  }
  return set;
}

// The quantile alone: what "calibrating L scores" costs once the scores exist. conformal_quantile
// takes its scores by value, so a plain call would time a copy and an allocation too. Here the
// work vector is refilled (copy + allocation) OUTSIDE the timed region and moved into the call,
// and only the call is timed (manual timing with steady_clock, UseManualTime): the rank, the NaN
// scan and nth_element, plus the free of the moved-in buffer (tens of ns).
void BM_Calibrate(benchmark::State& state) {
  const std::size_t n = static_cast<std::size_t>(state.range(0));
  std::mt19937_64 rng(1);
  std::exponential_distribution<double> e(1.0);
  std::vector<double> scores(n);
  for (auto& s : scores) s = e(rng);
  std::vector<double> work;
  for (auto _ : state) {
    work = scores;  // untimed: copy + allocation
    const auto t0 = std::chrono::steady_clock::now();
    auto q = conformal_quantile(std::move(work), 0.1);
    benchmark::DoNotOptimize(q);
    const auto t1 = std::chrono::steady_clock::now();
    state.SetIterationTime(std::chrono::duration<double>(t1 - t0).count());
  }
  state.counters["L"] = double(n);
  state.counters["ns_per_score"] = benchmark::Counter(double(n), benchmark::Counter::kIsIterationInvariantRate | benchmark::Counter::kInvert);
}
BENCHMARK(BM_Calibrate)->Arg(200)->Arg(12000)->UseManualTime()->Unit(benchmark::kMicrosecond);

// The copying call as a caller writes it (the scores stay the caller's): copy + allocation + the
// quantile, for comparison with BM_Calibrate.
void BM_Calibrate_CopyingCall(benchmark::State& state) {
  const std::size_t n = static_cast<std::size_t>(state.range(0));
  std::mt19937_64 rng(1);
  std::exponential_distribution<double> e(1.0);
  std::vector<double> scores(n);
  for (auto& s : scores) s = e(rng);
  for (auto _ : state) {
    auto q = conformal_quantile(scores, 0.1);
    benchmark::DoNotOptimize(q);
  }
  state.counters["L"] = double(n);
}
BENCHMARK(BM_Calibrate_CopyingCall)->Arg(200)->Arg(12000)->Unit(benchmark::kMicrosecond);

// Scores of every instance (N = 9 keypoints) + the quantile, per score type.
template <class Score>
void BM_CalibrateScores(benchmark::State& state) {
  const auto set = make_set(static_cast<std::size_t>(state.range(0)));
  const KeypointCalibrator<Score> cal(0.1);
  for (auto _ : state) {
    auto q = cal.calibrate(set);
    benchmark::DoNotOptimize(q);
  }
  state.counters["L"] = double(state.range(0));
}
BENCHMARK_TEMPLATE(BM_CalibrateScores, PaperDetScore)->Arg(200)->Arg(12000)->Unit(benchmark::kMicrosecond);
BENCHMARK_TEMPLATE(BM_CalibrateScores, ScaleNormalizedScore)->Arg(200)->Arg(12000)->Unit(benchmark::kMicrosecond);
BENCHMARK_TEMPLATE(BM_CalibrateScores, MahalanobisScore)->Arg(200)->Arg(12000)->Unit(benchmark::kMicrosecond);
BENCHMARK_TEMPLATE(BM_CalibrateScores, EuclideanScore)->Arg(200)->Arg(12000)->Unit(benchmark::kMicrosecond);
}  // namespace

BENCHMARK_MAIN();
