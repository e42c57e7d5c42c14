// Scores, conformal quantile and keypoint calibration (keypoints/, scores/, calibration/).
#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <vector>

#include "conformal_pose/calibration/conformal_quantile.hpp"
#include "conformal_pose/calibration/keypoint_calibrator.hpp"
#include "conformal_pose/keypoints/heatmap.hpp"
#include "conformal_pose/scores/nonconformity_scores.hpp"
#include "test_util.hpp"

using namespace conformal_pose;
using Catch::Matchers::Contains;

namespace {

// Independent reference: eps = a / b exactly in rationals, integer arithmetic only.
std::size_t exact_rank_rational(std::size_t n, long a, long b) {
  const long num = static_cast<long>(n + 1) * (b - a);  // (n+1)(1-eps) = num / b
  return static_cast<std::size_t>((num + b - 1) / b);   // ceil
}
std::size_t paper_rank_rational(std::size_t n, long a, long b) {
  const long m = static_cast<long>(n) * a / b;  // floor(n eps)
  return m == 0 ? n + 1 : n - static_cast<std::size_t>(m) + 1;
}

// q by full sort and index: the brute-force reference.
double sorted_quantile(std::vector<double> s, std::size_t rank) {
  if (rank > s.size()) return std::numeric_limits<double>::infinity();
  std::sort(s.begin(), s.end());
  return s[rank - 1];
}

KeypointGaussian<double> random_gaussian(std::mt19937_64& rng, double sigma_scale = 3.0) {
  std::uniform_real_distribution<double> u(0.0, 1.0);
  const double a = sigma_scale * (0.5 + u(rng)), b = sigma_scale * (0.5 + u(rng)), th = 3.14159 * u(rng);
  Eigen::Matrix2d V;
  V << std::cos(th), -std::sin(th), std::sin(th), std::cos(th);
  const Eigen::Matrix2d S = V * Eigen::Vector2d(a * a, b * b).asDiagonal() * V.transpose();
  return KeypointGaussian<double>(Eigen::Vector2d(640 * u(rng), 480 * u(rng)), S);
}

// A detector whose true error is N(0, (m Sigma)) with m a miscalibration factor, fixed per keypoint.
struct SyntheticDetector {
  int N = 5;
  std::vector<double> miscal{0.8, 1.0, 1.3, 0.9, 1.6};
  CalibrationInstance<double> draw(std::mt19937_64& rng) const {
    std::normal_distribution<double> g(0.0, 1.0);
    CalibrationInstance<double> inst;
    for (int n = 0; n < N; ++n) {
      const KeypointGaussian<double> p = random_gaussian(rng);
      const Eigen::Matrix2d L = p.cov().llt().matrixL();
      const Eigen::Vector2d e = miscal[n] * (L * Eigen::Vector2d(g(rng), g(rng)));
      inst.predictions.push_back(p);
      inst.keypoints_gt.push_back(p.mean() + e);
    }
    return inst;
  }
};

}  // namespace

TEST_CASE("exact and paper ranks equal integer-arithmetic references", "[calibration]") {
  auto rng = cp_test::rng_for_test();
  std::uniform_int_distribution<long> bd(2, 1000);
  std::uniform_int_distribution<std::size_t> nd(1, 3000);
  for (int it = 0; it < 20000; ++it) {
    const long b = bd(rng);
    const long a = std::uniform_int_distribution<long>(1, b - 1)(rng);
    const std::size_t n = nd(rng);
    const double eps = double(a) / double(b);
    INFO("n=" << n << " eps=" << a << "/" << b);
    REQUIRE(conformal_rank(n, eps, QuantileRule::Exact) == exact_rank_rational(n, a, b));
    REQUIRE(conformal_rank(n, eps, QuantileRule::Paper) == paper_rank_rational(n, a, b));
    REQUIRE(conformal_rank(n, eps, QuantileRule::Paper) >= conformal_rank(n, eps, QuantileRule::Exact));
  }
}

TEST_CASE("fewest_calibration_scores is the first n with a finite rank, by a linear scan", "[calibration]") {
  for (QuantileRule rule : {QuantileRule::Exact, QuantileRule::Paper})
    for (double eps : {0.5, 0.3, 0.25, 0.2, 0.1, 1.0 - 0.9, 0.05, 0.01, 0.013, 0.001}) {
      std::size_t n = 1;
      while (conformal_rank(n, eps, rule) > n) ++n;
      INFO("eps=" << eps << " rule=" << to_string(rule));
      CHECK(fewest_calibration_scores(eps, rule) == n);
    }
  CHECK(fewest_calibration_scores(0.1) == 9);
  CHECK(fewest_calibration_scores(0.1, QuantileRule::Paper) == 10);
  CHECK_THROWS_WITH(fewest_calibration_scores(1.0), Catch::Contains("epsilon must lie in (0, 1)"));
}

TEST_CASE("rank boundaries and the (1-0.9)*10 trap", "[calibration]") {
  // (1 - 0.1) * 10 evaluates to 9.000000000000002 in doubles: a naive ceil gives 10 > n (infinite).
  CHECK(conformal_rank(9, 0.1) == 9);
  CHECK(conformal_rank(9, 1.0 - 0.9) == 9);  // 1 - 0.9 = 0.09999999999999998
  CHECK(conformal_rank(99, 0.1) == 90);
  CHECK(conformal_rank(199, 0.1) == 180);
  CHECK(conformal_rank(9, 0.1, QuantileRule::Paper) == 10);          // floor(0.9) = 0: infinite
  CHECK(conformal_rank(10, 0.1, QuantileRule::Paper) == 10);         // floor(1) = 1: the largest
  CHECK(conformal_rank(10, 1.0 - 0.9, QuantileRule::Paper) == 10);   // 10 (1-0.9) = 0.9999999999999998 counts as 1
  for (std::size_t n : {1u, 2u, 7u, 19u, 199u, 1999u}) {
    const double edge = 1.0 / double(n + 1);
    INFO("n=" << n);
    CHECK(conformal_rank(n, edge) == n);                          // smallest eps with a finite q
    CHECK(conformal_rank(n, edge * (1.0 - 1e-6)) == n + 1);       // just below: infinite
    CHECK(conformal_rank(n, edge * (1.0 + 1e-6)) == n);
  }
  // n = 1: only eps >= 1/2 gives a finite quantile.
  CHECK(conformal_rank(1, 0.5) == 1);
  CHECK(conformal_rank(1, 0.4999) == 2);
  CHECK(conformal_rank(1, 0.9999) == 1);
}

TEMPLATE_TEST_CASE("conformal quantile equals sort-and-index, with ties and infinities", "[calibration]", double, float) {
  auto rng = cp_test::rng_for_test();
  std::uniform_real_distribution<double> u(0.0, 1.0);
  for (int it = 0; it < 2000; ++it) {
    const std::size_t n = 1 + std::size_t(u(rng) * 400);
    const double eps = 0.001 + 0.998 * u(rng);
    const bool ties = it % 3 == 0;
    std::vector<TestType> s(n);
    std::vector<double> sd(n);
    for (std::size_t i = 0; i < n; ++i) {
      s[i] = ties ? TestType(std::floor(u(rng) * 5)) : TestType(u(rng) * 10);
      sd[i] = double(s[i]);
    }
    for (QuantileRule rule : {QuantileRule::Exact, QuantileRule::Paper}) {
      const auto q = conformal_quantile(s, eps, rule);
      const double ref = sorted_quantile(sd, conformal_rank(n, eps, rule));
      INFO("n=" << n << " eps=" << eps << " rule=" << to_string(rule));
      REQUIRE(q.n == n);
      REQUIRE(q.finite == std::isfinite(ref));
      if (q.finite) REQUIRE(double(q.quantile) == ref);
      else REQUIRE(std::isinf(double(q.quantile)));
      REQUIRE(q.coverage_lower == Approx(1.0 - eps));
      if (rule == QuantileRule::Exact) {
        REQUIRE(q.coverage_upper == Approx(std::min(1.0, 1.0 - eps + 1.0 / (n + 1))));
        // rank/(n+1), the coverage for continuous scores, lies in the band
        if (q.finite) REQUIRE(double(q.rank) / (n + 1) >= q.coverage_lower - 1e-12);
        if (q.finite) REQUIRE(double(q.rank) / (n + 1) < q.coverage_upper);
      }
    }
    const auto qe = conformal_quantile(s, eps, QuantileRule::Exact);
    const auto qp = conformal_quantile(s, eps, QuantileRule::Paper);
    REQUIRE(!(double(qp.quantile) < double(qe.quantile)));  // paper never less conservative
  }
}

TEST_CASE("scores: hand values and region == {score <= q}", "[scores]") {
  const KeypointGaussian<double> p(Eigen::Vector2d(10, 20), (Eigen::Matrix2d() << 4, 0, 0, 1).finished());
  const Eigen::Vector2d x(12, 20);  // d = (2, 0)
  CHECK(PaperDetScore::score(p, x) == Approx(1.0));           // 2 / sqrt(4)
  CHECK(ScaleNormalizedScore::score(p, x) == Approx(std::sqrt(2.0)));  // 2 / 4^(1/4)
  CHECK(MahalanobisScore::score(p, x) == Approx(1.0));        // sqrt(4 / 4)
  CHECK(EuclideanScore::score(p, x) == Approx(2.0));
  CHECK(PaperDetScore::radius(p, 3.0) == Approx(6.0));
  CHECK(ScaleNormalizedScore::radius(p, 3.0) == Approx(3.0 * std::sqrt(2.0)));

  auto rng = cp_test::rng_for_test();
  std::uniform_real_distribution<double> u(0.0, 1.0);
  auto check_score = [&](auto score_tag) {
    using S = decltype(score_tag);
    for (int it = 0; it < 500; ++it) {
      const KeypointGaussian<double> g = random_gaussian(rng);
      const double q = 0.1 + 5 * u(rng), th = 6.283185307179586 * u(rng);
      const KeypointRegion<double> k = score_region<S>(g, q);
      // boundary point along direction th: solve (c + s dir) on the region boundary
      const Eigen::Vector2d dir(std::cos(th), std::sin(th));
      const double m2 = k.mahalanobis_squared(g.mean() + dir);  // quadratic in the scale
      const Eigen::Vector2d xb = g.mean() + dir / std::sqrt(m2);
      INFO(S::name);
      REQUIRE(S::score(g, xb) == Approx(q).epsilon(1e-10));
      REQUIRE(k.contains(g.mean() + 0.999 * (xb - g.mean())));
      REQUIRE_FALSE(k.contains(g.mean() + 1.001 * (xb - g.mean())));
      REQUIRE(k.kind() == S::shape);
    }
  };
  check_score(PaperDetScore{});
  check_score(ScaleNormalizedScore{});
  check_score(MahalanobisScore{});
  check_score(EuclideanScore{});
  // Only q = +inf is the whole plane; NaN, -inf, 0 and negative quantiles are refused.
  const KeypointGaussian<double> g = random_gaussian(rng);
  const double inf = std::numeric_limits<double>::infinity();
  CHECK_FALSE(score_region<MahalanobisScore>(g, inf).bounded());
  CHECK_FALSE(score_region<EuclideanScore>(g, inf).bounded());
  for (const double bad : {std::numeric_limits<double>::quiet_NaN(), -inf, 0.0, -1.0}) {
    INFO(bad);
    CHECK_THROWS_AS(score_region<MahalanobisScore>(g, bad), conformal_pose::invalid_argument);
    CHECK_THROWS_AS(score_region<PaperDetScore>(g, bad), conformal_pose::invalid_argument);
  }
}

namespace {
// A user score (the contract in scores/nonconformity_scores.hpp): L-infinity distance, a square
// region is not representable, so it reports the circumscribing... no: it is a ball score with
// phi = ||d|| / trace(Sigma)^(1/2).
struct TraceScore {
  static constexpr const char* name = "trace";
  static constexpr RegionShape shape = RegionShape::Ball;
  template <class Scalar>
  static Scalar score(const KeypointGaussian<Scalar>& p, const Eigen::Matrix<Scalar, 2, 1>& x) {
    return (x - p.mean()).norm() / std::sqrt(p.cov().trace());
  }
  template <class Scalar>
  static Scalar radius(const KeypointGaussian<Scalar>& p, Scalar q) {
    return std::sqrt(p.cov().trace()) * q;
  }
};
struct NotAScore {
  static constexpr const char* name = "broken";
};
}  // namespace

TEST_CASE("a user score plugs into the calibrator, the contract trait rejects a broken one", "[scores]") {
  STATIC_REQUIRE(is_nonconformity_score<TraceScore>::value);
  STATIC_REQUIRE(is_nonconformity_score<MahalanobisScore>::value);
  STATIC_REQUIRE_FALSE(is_nonconformity_score<NotAScore>::value);
  auto rng = cp_test::rng_for_test();
  SyntheticDetector det;
  std::vector<CalibrationInstance<double>> cal;
  for (int i = 0; i < 99; ++i) cal.push_back(det.draw(rng));
  KeypointCalibrator<TraceScore> c(0.1);
  const auto q = c.calibrate(cal);
  REQUIRE(q.finite);
  REQUIRE(q.rank == 90);
  const auto s = c.scores(cal);
  REQUIRE(std::count_if(s.begin(), s.end(), [&](double v) { return v <= q.quantile; }) >= 90);
}

TEST_CASE("coverage by simulation lies in the binomial band around 1-eps to 1-eps+1/(n+1)", "[calibration][coverage]") {
  // One fresh calibration set and one fresh test instance per repetition, calibrated by the
  // KeypointCalibrator under test: the covered indicators are i.i.d. Bernoulli with p = k/(n+1),
  // k the rank, exactly, for continuous scores. The band is two-sided at a false-alarm rate of
  // 1e-4 per check (z = 3.89, normal approximation). At n = 20, eps = 0.1 the simulation has power
  // of its own (checked below, before the simulation): floor instead of ceil, and n instead of
  // n + 1, both give k = 18 (coverage 18/21 = 0.857 against the band [0.9, 0.948)), outside the
  // band by more than z of their own sd at 10000 repetitions, so a mutant passes with probability
  // < 1e-4. (At eps = 0.4 the same mutants give 12/21 = 0.571 against [0.6, 0.648): that would
  // need ~18000 repetitions; those runs check the band only.)
  SyntheticDetector det;
  const double z = 3.8906;
  auto sd = [](double p, int reps) { return std::sqrt(p * (1 - p) / reps); };
  auto run = [&](auto score_tag, std::size_t n, double eps) {
    using S = decltype(score_tag);
    auto rng = cp_test::rng_for_test(std::string(S::name) + std::to_string(n) + std::to_string(eps));
    const KeypointCalibrator<S> cal(eps);
    const int reps = n > 100 ? 3000 : 10000;
    const double lo = 1 - eps, hi = 1 - eps + 1.0 / (n + 1);
    if (n == 20 && eps == 0.1) {
      // Mutant ranks, integer arithmetic (eps = a/10): floor((n+1)(1-eps)) and ceil(n(1-eps)).
      const long a = std::lround(eps * 10);
      const long floor_rank = static_cast<long>(n + 1) * (10 - a) / 10;
      const long n_rank = (static_cast<long>(n) * (10 - a) + 9) / 10;
      for (const long k : {floor_rank, n_rank}) {
        const double p = double(k) / (n + 1);
        CAPTURE(k, p);
        REQUIRE(p + z * sd(p, reps) < lo - z * sd(lo, reps));
      }
    }
    int covered = 0;
    std::vector<CalibrationInstance<double>> calibration(n);
    for (int r = 0; r < reps; ++r) {
      for (std::size_t i = 0; i < n; ++i) calibration[i] = det.draw(rng);
      const auto q = cal.calibrate(calibration);
      const auto test = det.draw(rng);
      const auto regions = cal.regions(test.predictions, q);
      covered += all_contained(regions, test.keypoints_gt) ? 1 : 0;
    }
    const double p = double(covered) / reps;
    INFO(S::name << " n=" << n << " eps=" << eps << " coverage=" << p << " band [" << lo - z * sd(lo, reps) << ", "
                 << hi + z * sd(hi, reps) << "]");
    CHECK(p >= lo - z * sd(lo, reps));
    CHECK(p <= hi + z * sd(hi, reps));
  };
  for (std::size_t n : {20u, 200u}) {
    for (double eps : {0.1, 0.4}) {
      run(MahalanobisScore{}, n, eps);
      run(PaperDetScore{}, n, eps);
      run(EuclideanScore{}, n, eps);
    }
  }
  run(ScaleNormalizedScore{}, 20, 0.1);
}

TEST_CASE("infinite quantile gives whole-plane regions, radius cap", "[calibration]") {
  const KeypointGaussian<double> p(Eigen::Vector2d(1, 2), Eigen::Matrix2d::Identity() * 4.0);
  const auto q = conformal_quantile(std::vector<double>{1.0, 2.0, 3.0}, 0.1);  // rank 4 > 3
  REQUIRE_FALSE(q.finite);
  REQUIRE(q.rank == 4);
  const auto regions = KeypointCalibrator<MahalanobisScore>::regions({p}, q);
  REQUIRE_FALSE(regions[0].bounded());
  REQUIRE(regions[0].contains(Eigen::Vector2d(1e9, -1e9)));
  REQUIRE(std::isinf(regions[0].max_radius()));
  RegionOptions cap;
  cap.radius_cap_px = 800.0;  // the LM-O image diagonal
  const auto capped = KeypointCalibrator<PaperDetScore>::regions({p}, 1000.0, cap);
  REQUIRE(capped[0].max_radius() == Approx(800.0));
  const auto capped_inf = KeypointCalibrator<PaperDetScore>::regions({p}, q, cap);
  REQUIRE(capped_inf[0].bounded());
  REQUIRE(capped_inf[0].max_radius() == Approx(800.0));
  const auto small = KeypointCalibrator<PaperDetScore>::regions({p}, 3.0, cap);
  REQUIRE(small[0].max_radius() == Approx(12.0));  // sqrt(det) q = 4 * 3
}

TEST_CASE("bad input throws conformal_pose::invalid_argument naming the problem", "[calibration][errors]") {
  const Eigen::Vector2d m(1, 2);
  REQUIRE_THROWS_AS(KeypointGaussian<double>(m, (Eigen::Matrix2d() << 1, 0, 0, -1).finished()), invalid_argument);
  REQUIRE_THROWS_WITH(KeypointGaussian<double>(m, (Eigen::Matrix2d() << 1, 2, 2, 1).finished()),
                      Contains("not positive definite"));
  REQUIRE_THROWS_WITH(KeypointGaussian<double>(m, (Eigen::Matrix2d() << 1, 0.5, 0, 1).finished()), Contains("not symmetric"));
  REQUIRE_THROWS_WITH(KeypointGaussian<double>(m, (Eigen::Matrix2d() << NAN, 0, 0, 1).finished()), Contains("non-finite"));
  REQUIRE_THROWS_WITH(KeypointGaussian<double>(Eigen::Vector2d(NAN, 0), Eigen::Matrix2d::Identity()), Contains("mean"));
  REQUIRE_THROWS_WITH(KeypointGaussian<double>::isotropic(m, 0.0), Contains("sigma"));
  for (double eps : {0.0, 1.0, -0.1, 1.5, double(NAN)}) {
    REQUIRE_THROWS_WITH(conformal_quantile(std::vector<double>{1, 2, 3}, eps), Contains("epsilon"));
    REQUIRE_THROWS_WITH(KeypointCalibrator<MahalanobisScore>(eps), Contains("epsilon"));
  }
  REQUIRE_THROWS_WITH(conformal_quantile(std::vector<double>{}, 0.1), Contains("empty"));
  REQUIRE_THROWS_WITH(conformal_quantile(std::vector<double>{1.0, NAN}, 0.1), Contains("NaN"));
  KeypointCalibrator<MahalanobisScore> c(0.1);
  REQUIRE_THROWS_WITH(c.calibrate({}), Contains("empty"));
  CalibrationInstance<double> a;
  a.predictions = {KeypointGaussian<double>(m, Eigen::Matrix2d::Identity())};
  a.keypoints_gt = {m, m};
  REQUIRE_THROWS_WITH(c.calibrate({a}), Contains("does not match"));
  a.keypoints_gt = {Eigen::Vector2d(NAN, 1)};
  REQUIRE_THROWS_WITH(c.calibrate({a}), Contains("not finite"));
  CalibrationInstance<double> b = a;
  a.keypoints_gt = {m};
  b.predictions.push_back(b.predictions[0]);
  b.keypoints_gt = {m, m};
  REQUIRE_THROWS_WITH(c.calibrate({a, b}), Contains("keypoints"));
  REQUIRE_THROWS_WITH(KeypointRegion<double>::ball(m, -1.0), Contains("radius"));
  REQUIRE_THROWS_WITH(KeypointCalibrator<MahalanobisScore>::regions(a.predictions, double(NAN)), Contains("NaN"));
}

// Regressions found by fuzz/fuzz_core_calibration.cpp (inputs in tests/fuzz_corpus/fuzz_core_calibration/).
TEST_CASE("fuzz: a ball whose shape r^2 I is not representable is refused, not NaN membership", "[keypoints][fuzz]") {
  const Eigen::Vector2d c(320.0, 240.0);
  // r^2 = inf: every membership test was NaN, so the centre itself was "outside".
  CHECK_THROWS_AS(KeypointRegion<double>::ball(c, 1e200), conformal_pose::invalid_argument);
  // r^2 = 0 (underflow): a division by zero in the membership test.
  CHECK_THROWS_AS(KeypointRegion<double>::ball(c, 1e-200), conformal_pose::invalid_argument);
  // Large but representable: the centre is inside, a point 2 radii away is not.
  const auto k = KeypointRegion<double>::ball(c, 1e60);
  CHECK(k.contains(c));
  CHECK_FALSE(k.contains(c + Eigen::Vector2d(2e60, 0.0)));
  CHECK(k.max_radius() == Approx(1e60));
  CHECK(k.equivalent_radius() == Approx(1e60));
  // A radius cap outside the range is refused too.
  auto u = KeypointRegion<double>::unbounded(c, RegionShape::Ball);
  CHECK_THROWS_AS(u.cap_radius(1e200), conformal_pose::invalid_argument);
}

TEST_CASE("fuzz: a covariance whose determinant over/underflows is refused", "[keypoints][fuzz]") {
  const Eigen::Vector2d m(0.0, 0.0);
  CHECK_THROWS_AS(KeypointGaussian<double>(m, Eigen::Matrix2d::Identity() * 1e200), conformal_pose::invalid_argument);
  CHECK_THROWS_AS(KeypointGaussian<double>(m, Eigen::Matrix2d::Identity() * 1e-160), conformal_pose::invalid_argument);
  Eigen::Matrix2d S;
  S << 1e300, 0.0, 0.0, 1e-310;  // det 1e-10, but the inverse's entry 1e310 overflows
  CHECK_THROWS_AS(KeypointGaussian<double>(m, S), conformal_pose::invalid_argument);
  S << 1e150, 0.0, 0.0, 1e-150;  // det 1, inverse finite: fine
  CHECK_NOTHROW(KeypointGaussian<double>(m, S));
}

TEST_CASE("fuzz: a covariance singular to working precision is refused, not a region of radius 0", "[keypoints][fuzz]") {
  const Eigen::Vector2d m(320.0, 240.0);
  const double a = std::nextafter(1.0, 0.0);
  Eigen::Matrix2d S;
  S << a, a, a, 1.0;  // det = a (1 - a) = 1.1e-16 > 0, but S11 - S01^2 / S00 rounds to 0
  REQUIRE(S(0, 0) * S(1, 1) - S(0, 1) * S(1, 0) > 0.0);
  // It was accepted, and its region's centre was "outside" (0 / 0) with equivalent radius 0.
  CHECK_THROWS_WITH((KeypointGaussian<double>(m, S)), Contains("keypoint covariance is singular to working precision"));
  CHECK_THROWS_WITH(KeypointRegion<double>::ellipse(m, 3.0 * S), Contains("keypoint region shape"));
  const float af = std::nextafter(1.0f, 0.0f);
  Eigen::Matrix2f Sf;
  Sf << af, af, af, 1.0f;
  CHECK_THROWS_AS((KeypointGaussian<float>(Eigen::Vector2f::Zero(), Sf)), conformal_pose::invalid_argument);
  // Correlations 1 - k 2^-53 for k = 1..4096 and scales 1e-60..1e60: whatever is accepted factors,
  // so its region holds its centre, has a positive finite radius and a finite score for a near point.
  std::size_t accepted = 0;
  for (double scale : {1e-60, 1e-3, 1.0, 1e4, 1e60})
    for (int k = 1; k <= 4096; k *= 2) {
      const double c = 1.0 - k * std::ldexp(1.0, -53);
      Eigen::Matrix2d T;
      T << scale, c * scale, c * scale, scale;
      try {
        const KeypointGaussian<double> g(m, T);
        const auto r = MahalanobisScore::region(g, 2.0);
        ++accepted;
        CHECK(r.contains(m));
        CHECK((r.equivalent_radius() > 0.0 && std::isfinite(r.equivalent_radius())));
        CHECK(std::isfinite(MahalanobisScore::score(g, Eigen::Vector2d(m + Eigen::Vector2d(1e-3, -1e-3) * std::sqrt(scale)))));
      } catch (const conformal_pose::invalid_argument& e) {
        CHECK_THAT(e.what(), Contains("singular to working precision") || Contains("not positive definite"));
      }
    }
  CHECK(accepted >= 5 * 6);  // k >= 128 (pivot >= 2.8e-14) factors at every scale
}

TEST_CASE("fuzz: Mahalanobis score of a distant keypoint is large, not NaN read as 0", "[scores][fuzz]") {
  Eigen::Matrix2d S;
  S << 1.0, 0.5, 0.5, 1.0;
  const KeypointGaussian<double> g(Eigen::Vector2d::Zero(), S);
  const Eigen::Vector2d far(1e200, 1e200);
  // The adjugate form gave S11 d0^2 - 2 S01 d0 d1 + S00 d1^2 = inf - inf = NaN, clamped to 0.
  const double s = MahalanobisScore::score(g, far);
  // d^T S^-1 d for d = a (1, 1): 2 a^2 / (1 + 0.5) -> sqrt(4/3) a.
  CHECK(s == Approx(std::sqrt(4.0 / 3.0) * 1e200).epsilon(1e-12));
  const auto k = MahalanobisScore::region(g, 3.0);
  CHECK_FALSE(k.contains(far));
  CHECK(k.mahalanobis_squared(Eigen::Vector2d(1.0, 1.0)) == Approx(4.0 / 3.0 / 9.0));
  // The ball scores divide before the norm: |d| = 1.4e308 overflows, |d| / sqrt(det) does not.
  const KeypointGaussian<double> wide(Eigen::Vector2d::Zero(), Eigen::Matrix2d::Identity() * 1e100);
  const Eigen::Vector2d huge(1e308, 1e308);
  CHECK(PaperDetScore::score(wide, huge) == Approx(std::sqrt(2.0) * 1e208).epsilon(1e-12));
  CHECK(EuclideanScore::score(wide, Eigen::Vector2d(1e200, 1e200)) == Approx(std::sqrt(2.0) * 1e200).epsilon(1e-12));
}

TEST_CASE("fuzz: conformal_rank refuses n >= 2^53 instead of returning a rank above n + 1", "[calibration][fuzz]") {
  // n = 15333583363383131652, eps = 1e-150 returned k = 15333583363383132160 > n + 1.
  CHECK_THROWS_AS(conformal_rank(std::size_t(15333583363383131652ull), 1e-150), conformal_pose::invalid_argument);
  CHECK_THROWS_AS(conformal_rank(~std::size_t(0), 0.5, QuantileRule::Paper), conformal_pose::invalid_argument);
  const std::size_t big = (std::size_t(1) << 53) - 2;  // n + 1 = 2^53 - 1, exact in double
  CHECK(conformal_rank(big, 1e-150) == big + 1);
  CHECK(conformal_rank(big, 0.5) == (big + 1) / 2 + 1);
}

TEST_CASE("heatmap moments: exact on small maps, a one-pass reference on random ones, options checked", "[keypoints][heatmap]") {
  const double inf = std::numeric_limits<double>::infinity();
  // Two pixels in row 2: weight 1 at column 1, 3 at column 3 (and a negative entry, clipped to 0).
  std::vector<double> map(5 * 7, 0.0);
  map[2 * 7 + 1] = 1.0;
  map[2 * 7 + 3] = 3.0;
  map[4 * 7 + 6] = -5.0;
  const HeatmapOptions o{4.0, 1.5, 1.0 / 12.0};
  const HeatmapMoments m = heatmap_moments(map.data(), 5, 7, o);
  REQUIRE(m.ok);
  CHECK(m.mean(0) == 4.0 * 2.5 + 1.5);
  CHECK(m.mean(1) == 4.0 * 2.0 + 1.5);
  CHECK(m.cov(0, 0) == Approx(16.0 * (0.75 + 1.0 / 12.0)).epsilon(1e-15));
  CHECK(m.cov(1, 1) == Approx(16.0 / 12.0).epsilon(1e-15));
  CHECK(m.cov(0, 1) == 0.0);
  CHECK(m.cov(1, 0) == m.cov(0, 1));
  // No positive mass: not ok (nothing else is promised).
  std::vector<double> empty(12, -1.0);
  CHECK_FALSE(heatmap_moments(empty.data(), 3, 4, HeatmapOptions{}).ok);
  // A random map against the one-pass textbook moments (well conditioned here).
  auto rng = cp_test::rng_for_test();
  std::uniform_real_distribution<double> u(-0.2, 1.0);
  std::vector<double> r(16 * 12);
  for (double& x : r) x = u(rng);
  double s = 0, su = 0, sv = 0, suu = 0, suv = 0, svv = 0;
  for (int v = 0; v < 16; ++v)
    for (int c = 0; c < 12; ++c) {
      const double w = std::max(0.0, r[v * 12 + c]);
      s += w, su += w * c, sv += w * v, suu += w * c * c, suv += w * c * v, svv += w * v * v;
    }
  const HeatmapMoments h = heatmap_moments(r.data(), 16, 12, HeatmapOptions{});
  REQUIRE(h.ok);
  CHECK(h.mean(0) == Approx(su / s).epsilon(1e-13));
  CHECK(h.mean(1) == Approx(sv / s).epsilon(1e-13));
  CHECK(h.cov(0, 0) == Approx(suu / s - (su / s) * (su / s) + 1.0 / 12.0).epsilon(1e-11));
  CHECK(h.cov(0, 1) == Approx(suv / s - (su / s) * (sv / s)).epsilon(1e-11));
  CHECK(h.cov(1, 1) == Approx(svv / s - (sv / s) * (sv / s) + 1.0 / 12.0).epsilon(1e-11));
  // Options
  CHECK_THROWS_WITH(check_heatmap_options({0.0, 0.0, 0.1}), Contains("stride: must be positive and finite"));
  CHECK_THROWS_WITH(check_heatmap_options({1.0, inf, 0.1}), Contains("offset: must be finite"));
  CHECK_THROWS_WITH(check_heatmap_options({1.0, 0.0, -0.1}), Contains("pixel_variance: must be >= 0 and finite"));
  CHECK_NOTHROW(check_heatmap_options(HeatmapOptions{}));
}
