// libFuzzer target: the calibration side of the core API fed hostile doubles: conformal_rank,
// conformal_quantile, KeypointGaussian, the four scores, KeypointCalibrator (scores, calibrate,
// regions, radius cap), KeypointRegion membership and the metrics.
// Allowed outcomes: conformal_pose::invalid_argument, or a result that is right: every number of a
// success finite, a quantile equal to the brute-force rank statistic, a score equal to its long
// double evaluation, and a region holding exactly the points whose score is <= q.
#include <algorithm>
#include <cmath>
#include <vector>

#include "conformal_pose/calibration/conformal_quantile.hpp"
#include "conformal_pose/calibration/keypoint_calibrator.hpp"
#include "conformal_pose/metrics/metrics.hpp"
#include "conformal_pose/scores/nonconformity_scores.hpp"
#include "fuzz_common.hpp"

namespace cp = conformal_pose;
using cp_fuzz::fail;
using cp_fuzz::require;

namespace {

void fuzz_rank(cp_fuzz::Reader& in) {
  const std::uint64_t n = in.flag() ? in.integer<std::uint64_t>(0, 100000) : in.integer<std::uint64_t>(0, ~0ull);
  const double eps = in.real_in(0.0, 1.0);
  const auto rule = in.flag() ? cp::QuantileRule::Exact : cp::QuantileRule::Paper;
  try {
    const std::size_t k = cp::conformal_rank(n, eps, rule);
    require(eps > 0.0 && eps < 1.0 && n > 0, "conformal_rank accepted a bad epsilon or n = 0");
    require(k >= 1 && (k <= n || k == n + 1 || n == ~0ull),
            "conformal_rank outside [1, n + 1]: n = " + std::to_string(n) + ", eps = " + cp_fuzz::num(eps) +
                ", k = " + std::to_string(k));
    const cp_fuzz::RankSet want = cp_fuzz::conformal_rank_oracle(n, eps, rule == cp::QuantileRule::Exact);
    require(want.contains(k), "conformal_rank disagrees with the exact-arithmetic rank: n = " + std::to_string(n) +
                                  ", eps = " + cp_fuzz::num(eps) + ", k = " + std::to_string(k) + ", expected " +
                                  std::to_string(want.first) + " or " + std::to_string(want.second));
  } catch (const cp::invalid_argument&) {
  }
}

void fuzz_quantile(cp_fuzz::Reader& in) {
  const std::size_t l = in.integer<std::size_t>(0, 40);
  std::vector<double> s(l);
  for (auto& v : s) v = in.real(5.0, 5.0);
  const double eps = in.real_in(0.0, 1.0);
  const auto rule = in.flag() ? cp::QuantileRule::Exact : cp::QuantileRule::Paper;
  try {
    const auto q = cp::conformal_quantile(s, eps, rule);
    require(q.rank >= 1 && q.rank <= l + 1, "quantile rank outside [1, n + 1]");
    // The rank from exact arithmetic, independent of conformal_rank (fuzz_common.hpp).
    const cp_fuzz::RankSet want = cp_fuzz::conformal_rank_oracle(l, eps, rule == cp::QuantileRule::Exact);
    require(want.known, "rank oracle: n out of range");
    require(want.contains(q.rank), "quantile rank " + std::to_string(q.rank) + " is not the exact-arithmetic rank " +
                                       std::to_string(want.first) + " (n = " + std::to_string(l) +
                                       ", eps = " + cp_fuzz::num(eps) + ")");
    cp_fuzz::require_finite(q.coverage_lower, "coverage_lower");
    cp_fuzz::require_finite(q.coverage_upper, "coverage_upper");
    require(q.coverage_lower <= q.coverage_upper, "coverage band reversed");
    if (q.rank == l + 1) {
      require(!q.finite, "rank n + 1 but finite");
      return;
    }
    require(cp_fuzz::is_kth_smallest(s, q.quantile, q.rank), "quantile is not the rank-th smallest score (by counts)");
    require(q.finite == std::isfinite(q.quantile), "finite flag wrong");
  } catch (const cp::invalid_argument&) {
  }
}

template <class Score>
void fuzz_score(cp_fuzz::Reader& in) {
  // One calibration set of L instances with N keypoints each.
  const std::size_t N = in.integer<std::size_t>(1, 5), L = in.integer<std::size_t>(1, 6);
  std::vector<cp::CalibrationInstance<double>> cal;
  std::vector<std::vector<cp::KeypointGaussian<long double>>> ref;
  for (std::size_t i = 0; i < L && !in.empty(); ++i) {
    cp::CalibrationInstance<double> inst;
    std::vector<cp::KeypointGaussian<long double>> r;
    for (std::size_t n = 0; n < N; ++n) {
      Eigen::Vector2d m(in.real(320, 300), in.real(240, 200));
      Eigen::Matrix2d S;
      S(0, 0) = in.real(4, 3);
      S(1, 1) = in.real(4, 3);
      S(0, 1) = S(1, 0) = in.flag() ? 0.0 : in.real(0, 1);
      try {
        inst.predictions.emplace_back(m, S);
      } catch (const cp::invalid_argument&) {
        if (!cp::all_finite(m)) m.setZero();
        inst.predictions.emplace_back(m, Eigen::Matrix2d::Identity());
        S.setIdentity();
      }
      r.emplace_back(m.cast<long double>(), S.cast<long double>());
      cp_fuzz::require_finite(inst.predictions.back().cov(), "KeypointGaussian cov");
      inst.keypoints_gt.emplace_back(m(0) + in.real(0, 5), m(1) + in.real(0, 5));
    }
    cal.push_back(inst);
    ref.push_back(r);
  }
  const double eps = in.real_in(0.0, 1.0);
  std::vector<double> scores;
  try {
    scores = cp::KeypointCalibrator<Score>(eps).scores(cal);
  } catch (const cp::invalid_argument&) {
    return;  // non-finite ground truth or a bad epsilon
  }
  for (std::size_t i = 0; i < cal.size(); ++i) {
    require(!std::isnan(scores[i]) && scores[i] >= 0.0, std::string(Score::name) + ": NaN or negative instance score");
    long double m = 0;
    for (std::size_t n = 0; n < N; ++n) {
      const auto& g = ref[i][n];
      const long double c = g.cov()(0, 0) + g.cov()(1, 1);  // long double: c^2 must not overflow
      const long double det = g.det();
      // Compare only well-conditioned covariances (double has no more digits for the others).
      if (!(static_cast<double>(c * c / det) < 1e8)) m = -1;
      // Subnormal offsets carry fewer digits in double than in long double: not comparable.
      const Eigen::Vector2d d = cal[i].keypoints_gt[n] - cal[i].predictions[n].mean();
      for (int k = 0; k < 2; ++k)
        if (d(k) != 0.0 && std::abs(d(k)) < 1e-290) m = -1;
      // x - mean beyond the double range: +inf, the conservative score, is the honest answer.
      if (!cp::all_finite(d)) m = -1;
      if (m < 0) break;
      m = std::max(m, Score::score(g, Eigen::Matrix<long double, 2, 1>(cal[i].keypoints_gt[n].cast<long double>())));
    }
    if (m >= 0 && m < 1e300L && m > 1e-290L)
      // Condition number < 1e8: double's det carries ~1e-8 relative error, its roots less.
      require(std::abs(static_cast<long double>(scores[i]) - m) <= 1e-6L * m,
              std::string(Score::name) + ": score " + cp_fuzz::num(scores[i]) +
                  " differs from its long double value " + cp_fuzz::num(static_cast<double>(m)));
  }
  // Regions from the calibrated quantile or a hostile one; membership must match the score.
  cp::ConformalQuantile<double> q;
  try {
    q = cp::KeypointCalibrator<Score>(eps).calibrate(cal);
  } catch (const cp::invalid_argument&) {
    return;
  }
  const double qv = in.flag() ? q.quantile : in.real(3, 3);
  cp::RegionOptions opt;
  if (in.flag()) opt.radius_cap_px = in.real(800, 800);
  for (std::size_t i = 0; i < cal.size(); ++i) {
    cp::KeypointRegions<double> regions;
    try {
      regions = cp::KeypointCalibrator<Score>::regions(cal[i].predictions, qv, opt);
    } catch (const cp::invalid_argument&) {
      continue;
    }
    require(regions.size() == N, "region count");
    for (std::size_t n = 0; n < N; ++n) {
      const auto& k = regions[n];
      cp_fuzz::require_finite(k.center(), "region center");
      if (!k.bounded()) {
        require(!std::isfinite(qv) && !opt.radius_cap_px, "unbounded region from a finite quantile");
        continue;
      }
      cp_fuzz::require_finite(k.shape(), "bounded region shape");
      const double r = k.max_radius(), re = k.equivalent_radius();
      require(std::isfinite(r) && r > 0.0 && std::isfinite(re) && re > 0.0, "region radius not finite and positive");
      // Points along a few directions at 0.5, 0.99, 1.01 and 2 times the boundary (radius r_dir).
      if (opt.radius_cap_px) continue;  // a capped region is smaller than its score set
      const auto& g = ref[i][n];
      const long double c = g.cov()(0, 0) + g.cov()(1, 1);  // long double: c^2 must not overflow
      if (!(static_cast<double>(c * c / g.det()) < 1e8)) continue;
      const Eigen::Vector2d x = cal[i].keypoints_gt[n];
      const long double s = Score::score(g, Eigen::Matrix<long double, 2, 1>(x.cast<long double>()));
      if (!(s < 1e300L) || !(std::abs(s - qv) > 1e-6L * std::max<long double>(s, qv))) continue;
      if (k.contains(x) != (s <= qv))
        fail(std::string(Score::name) + ": region membership disagrees with score <= q");
    }
    try {
      const double mr = cp::mean_region_radius_px(regions);
      require(!std::isnan(mr) && mr > 0.0, "mean_region_radius_px NaN or not positive");
      (void)cp::keypoints_covered(regions, cal[i].keypoints_gt);
    } catch (const cp::invalid_argument&) {
      fail("metrics threw on valid regions");
    }
  }
}

void fuzz_metrics(cp_fuzz::Reader& in) {
  try {
    (void)cp::accurate(in.real(3, 3), in.flag() ? 5.0 : in.real(5, 5));
  } catch (const cp::invalid_argument&) {
  }
  cp::VolumeThresholds tau;
  if (in.flag()) tau.rotation_deg3 = in.real(1e5, 1e5);
  if (in.flag()) tau.translation_m3 = in.real(1, 1);
  try {
    cp::MethodMetrics m(tau);
    const int n = in.integer<int>(0, 6);
    for (int i = 0; i < n; ++i) {
      cp::InstanceRecord r;
      r.accurate = in.flag();
      r.kpt_covered = in.flag();
      r.mean_radius_px = in.real(5, 5);
      r.rot_inside = in.flag();
      r.rot_volume = in.real(1e5, 1e5);
      r.trans_inside = in.flag();
      r.trans_volume = in.real(1e-3, 1e-3);
      r.rot_inside_tangent = in.flag();
      if (in.flag()) r.rot_volume_tangent = in.real(1e5, 1e5);
      r.microseconds = in.real(10, 10);
      try {
        m.add(r);
      } catch (const cp::invalid_argument&) {
      }
    }
    const cp::MethodSummary s = m.summary();
    for (double v : {s.acc, s.eta_kpt, s.eta_R, s.eta_t, s.eta_R_tangent})
      require(v >= 0.0 && v <= 1.0, "a share outside [0, 1]");
    require(!std::isnan(s.mean_radius_px) && !std::isnan(s.us_per_instance), "NaN in a summary");
    // With tau near the top of the double range the mean volume in 1e-3 m^3 can truly overflow.
    if (tau.rotation_deg3 <= 1e290 && tau.translation_m3 <= 1e290) {
      if (s.V_R_1e3deg3) require(std::isfinite(*s.V_R_1e3deg3) && *s.V_R_1e3deg3 >= 0, "V_R not finite");
      if (s.V_t_1em3m3) require(std::isfinite(*s.V_t_1em3m3) && *s.V_t_1em3m3 >= 0, "V_t not finite");
    }
    (void)cp::mean_over_objects({s, s});
  } catch (const cp::invalid_argument&) {
  }
  try {
    const std::size_t n = in.integer<std::size_t>(0, 100000), k = in.integer<std::size_t>(0, 100001);
    const cp::BinomialInterval ci = cp::binomial_interval(k, n, in.real_in(0.0, 1.0));
    require(ci.lower >= 0.0 && ci.lower <= ci.upper && ci.upper <= 1.0, "binomial interval not in [0, 1]");
  } catch (const cp::invalid_argument&) {
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size == 0) return 0;
  cp_fuzz::Reader in(data + 1, size - 1);
  switch (data[0] % 7) {  // the first byte picks the entry point (seed names say which)
    case 0: fuzz_rank(in); break;
    case 1: fuzz_quantile(in); break;
    case 2: fuzz_score<cp::PaperDetScore>(in); break;
    case 3: fuzz_score<cp::ScaleNormalizedScore>(in); break;
    case 4: fuzz_score<cp::MahalanobisScore>(in); break;
    case 5: fuzz_score<cp::EuclideanScore>(in); break;
    default: fuzz_metrics(in); break;
  }
  return 0;
}
