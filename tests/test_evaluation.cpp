// The evaluation behind `conformal-pose evaluate` (examples/evaluation/): coverage of the calibrated
// methods against their finite-sample guarantees, results.json's exact schema, determinism.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include <catch2/catch.hpp>

#include "test_util.hpp"

#if !defined(CONFORMAL_POSE_HAVE_BASELINES) && defined(__has_include)
#if __has_include(<libqhull_r/qhull_ra.h>)
#define CONFORMAL_POSE_HAVE_BASELINES 1  // tests/CMakeLists.txt links conformal_pose::baselines when qhull is found
#endif
#endif

#include "../examples/evaluation/methods.hpp"
#include "../examples/evaluation/report.hpp"
#include "../examples/evaluation/svg.hpp"

namespace {

namespace cp = conformal_pose;
namespace ev = conformal_pose::evaluation;
using cp_eval::Method;

/// The first `objects` LM-O splits of a replica.
std::vector<ev::EvaluationSplit> lmo_small(std::uint64_t seed, int cal, int test, std::size_t objects) {
  std::vector<ev::EvaluationSplit> s = ev::make_lmo_replica(seed, cal, test);
  s.resize(objects);
  return s;
}

/// Beta(a, b) quantile by bisection on the regularized incomplete beta (monotone in x).
double beta_quantile(double p, double a, double b) {
  double lo = 0.0, hi = 1.0;
  for (int i = 0; i < 200; ++i) {
    const double mid = 0.5 * (lo + hi);
    if (cp::regularized_incomplete_beta(a, b, mid) < p) lo = mid;
    else hi = mid;
  }
  return 0.5 * (lo + hi);
}

/// Exact conformal rank for eps = 0.1 by integer arithmetic: ceil(9 (n+1) / 10).
std::size_t rank_for_eps_0_1(std::size_t n) { return (9 * (n + 1) + 9) / 10; }

/// One split's coverage event count X out of m, from a calibration of rank k among n scores.
/// Split conformal with continuous scores: the coverage conditional on the calibration set is
/// C ~ Beta(k, n + 1 - k) (Vovk 2012; Angelopoulos & Bates 2021, sec. 3.2), and X | C ~ Bin(m, C).
struct SplitCount {
  std::size_t X = 0, m = 0, k = 0, n = 0;
};

/// Per split, never flaky by construction: the 99.9% Clopper-Pearson interval of X/m must meet
/// the central 99.9% interval of C. The chance of a false alarm is <= 0.002 per split.
void check_split_consistent(const SplitCount& c, bool lower_only = false) {
  const cp::BinomialInterval ci = cp::binomial_interval(c.X, c.m, 0.999);
  const double a = double(c.k), b = double(c.n + 1 - c.k);
  const double c_lo = beta_quantile(0.0005, a, b), c_hi = beta_quantile(0.9995, a, b);
  INFO("X = " << c.X << " of m = " << c.m << ", rank " << c.k << " of n = " << c.n << "; CI [" << ci.lower << ", "
              << ci.upper << "], conditional coverage band [" << c_lo << ", " << c_hi << "]");
  CHECK(ci.upper >= c_lo);
  if (!lower_only) CHECK(ci.lower <= c_hi);
}

/// Pooled over independent splits (each its own calibration set): T = sum X_j is a sum of
/// beta-binomials, E[T] = sum m_j mu_j, Var[T] = sum m_j mu_j (1 - mu_j) (n_j + 1 + m_j) / (n_j + 2),
/// mu_j = k_j / (n_j + 1). Accept |T - E| <= 4 sd (normal tail 6e-5). The band's half-width on the
/// share scale is asserted < 0.03, so a coverage off by 0.05 cannot pass by luck.
void check_pooled(const std::vector<SplitCount>& cs, bool lower_only = false) {
  double T = 0, E = 0, V = 0, M = 0;
  for (const SplitCount& c : cs) {
    const double mu = double(c.k) / double(c.n + 1), m = double(c.m), n = double(c.n);
    T += double(c.X);
    E += m * mu;
    V += m * mu * (1 - mu) * (n + 1 + m) / (n + 2);
    M += m;
  }
  const double half = 4.0 * std::sqrt(V);
  INFO("pooled share " << T / M << ", expected " << E / M << " +- " << half / M << " over " << cs.size() << " splits");
  CHECK(half / M < 0.03);
  CHECK(T >= E - half);
  if (!lower_only) CHECK(T <= E + half);
}

std::size_t count_of(double share, std::size_t n) { return static_cast<std::size_t>(std::llround(share * double(n))); }

/// Test instances whose true pose block may be inside its region: covered (inside and not Out) or
/// Out. The guarantee is on "inside"; the metric also counts a region over tau as a miss, so where
/// the fitted replica's regions are often Out (the glue's rotations) only this count bounds it.
std::size_t covered_or_out(double share, std::size_t out, std::size_t m) { return std::min(m, count_of(share, m) + out); }

cp_eval::EvaluationOptions deterministic_options(double eps = 0.1) {
  cp_eval::EvaluationOptions o;
  o.epsilon = eps;
  o.methods = {Method::PaperUnit, Method::OursPoseConformal};
  o.threads = 2;
  return o;
}

/// Collects, per split, the counts of eta_kpt (keypoint rank) and of eta_R / eta_t of ours-pose-conformal.
struct Pools {
  std::vector<SplitCount> kpt_paper, kpt_mahalanobis, pose_R, pose_t;
};

void collect(const cp_eval::EvaluationResult& r, Pools& p) {
  for (std::size_t s = 0; s < r.splits.size(); ++s) {
    const auto& cal = r.splits[s].calibration;
    const std::size_t m = r.splits[s].test_images, n = r.splits[s].calibration_images;
    // paper-unit without symmetry handling (the default), the ours-* methods with it.
    const cp_eval::KeypointCalibration& paper = cal.keypoints(false);
    const cp_eval::KeypointCalibration& ours = cal.keypoints(true);
    REQUIRE(paper.paper_det.n == n);
    REQUIRE(paper.paper_det.rank == rank_for_eps_0_1(n));  // the exact rule, independently computed
    REQUIRE(ours.mahalanobis.rank == rank_for_eps_0_1(n));
    REQUIRE(cal.pose_euler);
    REQUIRE(cal.pose_tangent);
    REQUIRE(cal.pose_euler->rotation.rank == rank_for_eps_0_1(n));
    REQUIRE(cal.pose_euler->translation.rank == rank_for_eps_0_1(n));
    REQUIRE(cal.pose_euler->finite);
    const cp::MethodSummary pu = r.summary(s, Method::PaperUnit);
    const cp::MethodSummary pc = r.summary(s, Method::OursPoseConformal);
    REQUIRE(pu.instances == m);
    REQUIRE(pc.instances == m);
    p.kpt_paper.push_back({count_of(pu.eta_kpt, m), m, paper.paper_det.rank, n});
    p.kpt_mahalanobis.push_back({count_of(pc.eta_kpt, m), m, ours.mahalanobis.rank, n});
    p.pose_R.push_back({count_of(pc.eta_R, m), m, cal.pose_euler->rotation.rank, n});
    p.pose_t.push_back({count_of(pc.eta_t, m), m, cal.pose_euler->translation.rank, n});
    // paper-unit: reported, no claim; only that it is a share of the same instances.
    CHECK(pu.eta_R >= 0.0);
    CHECK(pu.eta_R <= 1.0);
    CHECK(pu.out_R + pu.out_t <= 2 * m);
  }
}

void check_pools(const Pools& p) {
  for (const auto& c : p.kpt_paper) check_split_consistent(c);
  for (const auto& c : p.kpt_mahalanobis) check_split_consistent(c);
  // Pose coverage: the guarantee is a lower bound (an Out region only lowers it).
  for (const auto& c : p.pose_R) check_split_consistent(c, true);
  for (const auto& c : p.pose_t) check_split_consistent(c, true);
  check_pooled(p.kpt_paper);
  check_pooled(p.kpt_mahalanobis);
  check_pooled(p.pose_R, true);
  check_pooled(p.pose_t, true);
}

}  // namespace

TEST_CASE("LM-O replica: eta_kpt within the conformal band, pose-conformal eta_R, eta_t >= 1 - eps",
          "[evaluation][statistics]") {
  // 8 seeds x 2 objects x (200 calibration, 300 test): 16 independent calibration sets, 4800 instances.
  Pools p;
  const std::uint64_t base = cp_test::seed_from_test_name();
  for (std::uint64_t i = 0; i < 8; ++i) {
    const auto splits = lmo_small(base + i, 200, 300, 2);
    collect(cp_eval::evaluate("lmo", splits, deterministic_options()), p);
  }
  check_pools(p);
}

TEST_CASE("SPEED replica: eta_kpt within the conformal band, pose-conformal eta_R, eta_t >= 1 - eps",
          "[evaluation][statistics]") {
  // 3 seeds x 6 folds x (200 calibration, 200 test): 18 calibration sets, 3600 instances.
  Pools p;
  const std::uint64_t base = cp_test::seed_from_test_name();
  for (std::uint64_t i = 0; i < 3; ++i) {
    const auto splits = ev::make_speed_replica(base + i, 2400, 6);
    collect(cp_eval::evaluate("speed", splits, deterministic_options()), p);
  }
  check_pools(p);
}

TEST_CASE("the coverage checks have power: a wrong epsilon is detected", "[evaluation][statistics]") {
  // Calibrating at eps = 0.2 while claiming 0.1 must fail the pooled eta_kpt band of 0.1 (the
  // main tests assert that band's half-width is < 0.03, so a shift of 0.05 fails there too).
  const std::uint64_t base = cp_test::seed_from_test_name();
  double T = 0, E = 0, V = 0, M = 0;
  for (std::uint64_t i = 0; i < 3; ++i) {
    const auto splits = lmo_small(base + i, 200, 300, 2);
    cp_eval::EvaluationOptions o = deterministic_options(0.2);
    o.methods = {Method::PaperUnit};
    const auto r = cp_eval::evaluate("lmo", splits, o);
    for (std::size_t s = 0; s < r.splits.size(); ++s) {
      const std::size_t m = r.splits[s].test_images, n = r.splits[s].calibration_images;
      const double mu = double(rank_for_eps_0_1(n)) / double(n + 1);
      T += double(count_of(r.summary(s, Method::PaperUnit).eta_kpt, m));
      E += double(m) * mu;
      V += double(m) * mu * (1 - mu) * (double(n) + 1 + double(m)) / (double(n) + 2);
      M += double(m);
    }
  }
  INFO("pooled share " << T / M << " vs claimed " << E / M);
  CHECK(T < E - 4.0 * std::sqrt(V));
}

#ifdef CONFORMAL_POSE_HAVE_BASELINES

namespace {

cp_eval::EvaluationOptions all_methods_small() {
  cp_eval::EvaluationOptions o;
  o.epsilon = 0.1;
  o.seed = 7;
  o.ransag_trials = 300;     // the names say 5000 / 1000; kept small for the sanitizer builds
  o.monte_carlo_draws = 40;
  return o;
}

/// results.json without the timings, which are the only thing allowed to differ between runs.
cp_eval::ojson without_timings(cp_eval::ojson j) {
  for (auto& [name, m] : j["methods"].items()) {
    (void)name;
    m["mean"].erase("us_per_instance");
    for (auto& [obj, s] : m["per_object"].items()) {
      (void)obj;
      s.erase("us_per_instance");
    }
  }
  return j;
}

}  // namespace

TEST_CASE("results.json has exactly the documented keys", "[evaluation][json]") {
  const auto splits = lmo_small(cp_test::seed_from_test_name(), 40, 6, 2);
  const auto r = cp_eval::evaluate("lmo", splits, all_methods_small());
  const cp_eval::ojson j = cp_eval::results_json(r);
  const auto keys = [](const cp_eval::ojson& o) {
    std::vector<std::string> k;
    for (auto it = o.begin(); it != o.end(); ++it) k.push_back(it.key());
    return k;
  };
  CHECK(keys(j) ==
        std::vector<std::string>{"dataset", "epsilon", "seed", "simulated_detector", "symmetry", "methods", "paper"});
  CHECK(j["dataset"] == "lmo");
  CHECK(j["epsilon"] == 0.1);
  CHECK(j["seed"] == splits.front().seed);
  CHECK(j["simulated_detector"] == true);
  CHECK(j["symmetry"] == "except-paper");
  // The paper's own figures for paper-unit, per object of the splits evaluated (ape, can), and its mean row.
  CHECK(keys(j["paper"]) == std::vector<std::string>{"method", "per_object", "mean"});
  CHECK(j["paper"]["method"] == "paper-unit");
  CHECK(keys(j["paper"]["per_object"]) == std::vector<std::string>{"ape", "can"});
  CHECK(j["paper"]["per_object"]["ape"]["eta_t"] == Approx(0.7052));
  CHECK(j["paper"]["per_object"]["can"]["eta_R"] == Approx(0.8998));
  CHECK(j["paper"]["mean"].is_null());  // only with all 8 objects
  const std::vector<std::string> P{"object_id", "acc", "eta_t", "eta_R", "V_t_1e-3m3", "out_t", "V_R_1e3deg3", "out_R"};
  CHECK(keys(j["paper"]["per_object"]["ape"]) == P);
  CHECK(keys(j["methods"]) == std::vector<std::string>{"paper-unit", "ours-linearized", "ours-pose-conformal", "ours-joint",
                                                        "ours-joint-product", "ransag-5000", "monte-carlo-1000"});
  const std::vector<std::string> M{"acc", "eta_R", "eta_R_tangent", "eta_kpt", "eta_pose", "eta_t", "instances", "mean_radius_px",
                                   "out_R", "out_t", "us_per_instance", "V_R_1e3deg3", "V_t_1e-3m3"};
  const auto sorted_keys = [&](const cp_eval::ojson& o) {
    auto k = keys(o);
    std::sort(k.begin(), k.end());
    return k;
  };
  std::vector<std::string> M_sorted = M;
  std::sort(M_sorted.begin(), M_sorted.end());
  for (const auto& [name, m] : j["methods"].items()) {
    INFO(name);
    CHECK(keys(m) == std::vector<std::string>{"mean", "per_object"});
    CHECK(sorted_keys(m["mean"]) == M_sorted);
    CHECK(keys(m["per_object"]) == std::vector<std::string>{"ape", "can"});
    for (const auto& [obj, s] : m["per_object"].items()) {
      INFO(obj);
      CHECK(sorted_keys(s) == M_sorted);
      CHECK(s["instances"] == 6);
      for (const char* share : {"acc", "eta_kpt", "eta_R", "eta_t", "eta_R_tangent", "eta_pose"}) {
        REQUIRE(s[share].is_number());
        CHECK(s[share].get<double>() >= 0.0);
        CHECK(s[share].get<double>() <= 1.0);
      }
      CHECK((s["V_R_1e3deg3"].is_null() || s["V_R_1e3deg3"].get<double>() > 0.0));
      CHECK((s["V_t_1e-3m3"].is_null() || s["V_t_1e-3m3"].get<double>() > 0.0));
      // A volume is null exactly when every region is Out.
      CHECK(s["V_R_1e3deg3"].is_null() == (s["out_R"].get<std::size_t>() == 6));
      CHECK(s["V_t_1e-3m3"].is_null() == (s["out_t"].get<std::size_t>() == 6));
    }
    CHECK(m["mean"]["instances"] == 12);
  }
  // RANSAG works on the paper-unit balls, ours-* share the Mahalanobis ellipses: same keypoint columns.
  for (std::size_t s = 0; s < 2; ++s) {
    CHECK(r.summary(s, Method::OursLinearized).eta_kpt == r.summary(s, Method::OursPoseConformal).eta_kpt);
    CHECK(r.summary(s, Method::OursLinearized).mean_radius_px == r.summary(s, Method::OursPoseConformal).mean_radius_px);
    CHECK(r.summary(s, Method::Ransag).eta_kpt == r.summary(s, Method::PaperUnit).eta_kpt);
    CHECK(r.summary(s, Method::Ransag).mean_radius_px == r.summary(s, Method::PaperUnit).mean_radius_px);
    // The whole pose needs both blocks: eta_pose <= min(eta_R tangent, eta_t) for the product-form rules.
    for (Method m : {Method::PaperUnit, Method::OursPoseConformal, Method::OursJointProduct}) {
      CHECK(r.summary(s, m).eta_pose <= r.summary(s, m).eta_R_tangent);
      CHECK(r.summary(s, m).eta_pose <= r.summary(s, m).eta_t);
    }
    CHECK(r.summary(s, Method::OursJoint).eta_kpt == r.summary(s, Method::OursPoseConformal).eta_kpt);
  }
}

TEST_CASE("evaluation is deterministic for a seed, whatever the thread count", "[evaluation][determinism]") {
  const auto splits = lmo_small(cp_test::seed_from_test_name(), 40, 5, 3);
  cp_eval::EvaluationOptions o = all_methods_small();
  o.threads = 2;
  const auto a = without_timings(cp_eval::results_json(cp_eval::evaluate("lmo", splits, o)));
  const auto b = without_timings(cp_eval::results_json(cp_eval::evaluate("lmo", splits, o)));
  o.threads = 1;
  const auto c = without_timings(cp_eval::results_json(cp_eval::evaluate("lmo", splits, o)));
  CHECK(a.dump() == b.dump());
  CHECK(a.dump() == c.dump());
  // ...and the seed matters: the sampling methods see other draws.
  o.seed = 8;
  const auto d = without_timings(cp_eval::results_json(cp_eval::evaluate("lmo", splits, o)));
  CHECK(a["methods"]["paper-unit"].dump() == d["methods"]["paper-unit"].dump());
  CHECK(a["methods"]["ransag-5000"].dump() != d["methods"]["ransag-5000"].dump());
}

TEST_CASE("SPEED results are keyed by fold, report and figures name the simulated detector", "[evaluation][report]") {
  const auto splits = ev::make_speed_replica(cp_test::seed_from_test_name(), 120, 6);
  const auto r = cp_eval::evaluate("speed", splits, all_methods_small());
  const cp_eval::ojson j = cp_eval::results_json(r);
  std::vector<std::string> folds;
  for (auto it = j["methods"]["paper-unit"]["per_object"].begin(); it != j["methods"]["paper-unit"]["per_object"].end();
       ++it)
    folds.push_back(it.key());
  CHECK(folds == std::vector<std::string>{"fold0", "fold1", "fold2", "fold3", "fold4", "fold5"});

  const std::string md = cp_eval::markdown_report(r);
  CHECK(md.find("SIMULATED detector") != std::string::npos);
  CHECK(md.find(r.detector.describe()) != std::string::npos);
  CHECK(md.find("seed " + std::to_string(r.seed)) != std::string::npos);
  for (Method m : r.methods) CHECK(md.find(std::string("| ") + cp_eval::method_name(m) + " |") != std::string::npos);

  const std::string cdf = cp_eval::svg::cdf_rotation_volume(r);
  const std::string box = cp_eval::svg::box_translation_volume(r);
  for (const std::string* s : {&cdf, &box}) {
    CHECK(s->rfind("<?xml", 0) == 0);
    CHECK(s->find("</svg>") != std::string::npos);
    CHECK(s->find("SIMULATED") != std::string::npos);
  }
  // One CDF curve per method and fold.
  std::size_t lines = 0;
  for (std::size_t pos = 0; (pos = cdf.find("<polyline", pos)) != std::string::npos; ++pos) ++lines;
  CHECK(lines == r.methods.size() * r.splits.size());
}

#endif  // CONFORMAL_POSE_HAVE_BASELINES

TEST_CASE("coverage sweep: eps 0.05 .. 0.5, coverage falls with eps", "[evaluation][report]") {
  const auto splits = lmo_small(cp_test::seed_from_test_name(), 60, 40, 2);
  const auto pts = cp_eval::coverage_sweep("lmo", splits, deterministic_options());
  REQUIRE(pts.size() == 10);
  for (std::size_t i = 0; i < pts.size(); ++i) CHECK(pts[i].epsilon == Approx(0.05 * double(i + 1)));
  // Same test images, smaller eps = larger quantile = nested regions: eta_kpt cannot grow with eps.
  for (std::size_t i = 1; i < pts.size(); ++i) {
    CHECK(pts[i].paper_unit.eta_kpt <= pts[i - 1].paper_unit.eta_kpt);
    CHECK(pts[i].pose_conformal.eta_kpt <= pts[i - 1].pose_conformal.eta_kpt);
  }
  const std::string s = cp_eval::svg::coverage_vs_epsilon(pts, "lmo", splits.front().seed);
  CHECK(s.find("</svg>") != std::string::npos);
  CHECK(s.find("pose-conformal eta_R") != std::string::npos);
  CHECK(s.find("joint eta_pose") != std::string::npos);
  for (const auto& p : pts) {
    CHECK(p.joint.eta_pose >= 0.0);
    CHECK(p.joint.eta_pose <= 1.0);
  }
}

TEST_CASE("write_files_atomically: all files or none", "[evaluation][report]") {
  namespace fs = std::filesystem;
  const fs::path dir = fs::temp_directory_path() / ("cp_eval_" + std::to_string(cp_test::seed_from_test_name()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  cp_eval::write_files_atomically({{dir / "a.json", "{}\n"}, {dir / "b.svg", "<svg/>\n"}});
  std::ifstream a(dir / "a.json");
  std::stringstream ss;
  ss << a.rdbuf();
  CHECK(ss.str() == "{}\n");
  CHECK(fs::exists(dir / "b.svg"));
  // The second target's directory does not exist: nothing new may appear, no temporary may stay.
  CHECK_THROWS(cp_eval::write_files_atomically({{dir / "c.json", "x"}, {dir / "missing" / "d.svg", "y"}}));
  CHECK_FALSE(fs::exists(dir / "c.json"));
  CHECK_FALSE(fs::exists(dir / "c.json.tmp"));
  std::size_t entries = 0;
  for (const auto& e : fs::directory_iterator(dir)) {
    (void)e;
    ++entries;
  }
  CHECK(entries == 2);
  fs::remove_all(dir);
}

// Issue 11: a failed image is scored as a failure with no pose, never with another image's pose
// (the estimator keeps its last solution between calls). The failing image sits between two good
// ones: its 9 keypoints on one pixel make some stage fail whichever it is.
TEST_CASE("a failed image counts as a failure, not with the previous image's pose", "[evaluation]") {
  ev::EvaluationSplit split = lmo_small(7, 60, 2, 1).front();
  const cp_eval::EvaluationOptions o = deterministic_options();
  const cp_eval::SplitCalibration c = cp_eval::impl::calibrate_split(split, o);
  ev::EvaluationInstance bad = split.test[0];
  cp::KeypointPrediction<double> one_pixel;
  for (const auto& g : bad.predictions) one_pixel.emplace_back(bad.predictions[0].mean(), g.cov());
  bad.predictions = one_pixel;
  const ev::EvaluationInstance good0 = split.test[0], good1 = split.test[1];

  cp_eval::MethodSplitResult clean, mixed;
  split.test = {good0, good1};
  cp_eval::impl::run_deterministic(Method::OursLinearized, split, c, o, clean);
  split.test = {good0, bad, good1};
  cp_eval::impl::run_deterministic(Method::OursLinearized, split, c, o, mixed);

  REQUIRE(clean.failures == 0);
  CHECK(mixed.failures == 1);
  REQUIRE(mixed.rotation_volume_deg3.size() == 3);
  CHECK(std::isinf(mixed.rotation_volume_deg3[1]));
  CHECK(std::isinf(mixed.translation_volume_m3[1]));
  // the good images are scored exactly as without the failure between them
  CHECK(mixed.rotation_volume_deg3[0] == clean.rotation_volume_deg3[0]);
  CHECK(mixed.rotation_volume_deg3[2] == clean.rotation_volume_deg3[1]);
  CHECK(mixed.translation_volume_m3[2] == clean.translation_volume_m3[1]);
  const cp::MethodSummary sm = mixed.metrics.summary(), sc = clean.metrics.summary();
  CHECK(sm.instances == 3);
  CHECK(sm.acc * 3.0 == Approx(sc.acc * 2.0));  // not accurate
  CHECK(sm.out_R == sc.out_R + 1);              // and Out
  CHECK(sm.eta_R * 3.0 == Approx(sc.eta_R * 2.0));  // and not covered
}

TEST_CASE("evaluate rejects bad options", "[evaluation]") {
  const auto splits = lmo_small(cp_test::seed_from_test_name(), 20, 2, 1);
  cp_eval::EvaluationOptions o = deterministic_options();
  o.epsilon = 1.0;
  CHECK_THROWS_AS(cp_eval::evaluate("lmo", splits, o), cp::invalid_argument);
  o = deterministic_options();
  o.methods.clear();
  CHECK_THROWS_AS(cp_eval::evaluate("lmo", splits, o), cp::invalid_argument);
  CHECK_THROWS_AS(cp_eval::evaluate("lmo", {}, deterministic_options()), cp::invalid_argument);
  auto no_test = splits;
  no_test[0].test.clear();
  CHECK_THROWS_AS(cp_eval::evaluate("lmo", no_test, deterministic_options()), cp::invalid_argument);
}

namespace {

/// Eggbox and glue, the symmetric LM-O objects, of a replica.
std::vector<ev::EvaluationSplit> lmo_symmetric(std::uint64_t seed, int cal, int test) {
  std::vector<ev::EvaluationSplit> all = ev::make_lmo_replica(seed, cal, test), out;
  for (auto& s : all)
    if (s.object_id == 10 || s.object_id == 11) out.push_back(std::move(s));
  return out;
}

/// ceil((1 - eps)(n + 1)) for eps = tenths / 10, in integers.
std::size_t rank_for_tenths(std::size_t n, std::size_t tenths) { return ((10 - tenths) * (n + 1) + 9) / 10; }

}  // namespace

TEST_CASE("the LM-O replica's symmetric objects: their share of images follows the flipped pose, the others none",
          "[evaluation][symmetry][statistics]") {
  const auto splits = ev::make_lmo_replica(cp_test::seed_from_test_name(), 100, 400);
  for (const auto& s : splits) {
    INFO(s.name);
    std::size_t flipped = 0, m = 0;
    for (const auto* part : {&s.calibration, &s.test})
      for (const auto& im : *part) {
        flipped += im.predicted_equivalent != 0;
        ++m;
        if (im.predicted_equivalent == 0) continue;
        // The predictions aim at the keypoints of T_gt * S: their error against those is the detector's.
        const auto eq = cp::equivalent_keypoints(s.camera, im.keypoints_3d, im.pose_gt, s.symmetry);
        REQUIRE(eq.size() == 1);
        double to_flip = 0, to_gt = 0;
        for (std::size_t n = 0; n < im.predictions.size(); ++n) {
          to_flip += (im.predictions[n].mean() - eq[0][n]).norm();
          to_gt += (im.predictions[n].mean() - im.keypoints_2d_gt[n]).norm();
        }
        CHECK(to_flip < to_gt);
      }
    if (s.object_id == 10 || s.object_id == 11) {
      CHECK(s.symmetry.size() == 2);
      const cp::BinomialInterval ci = cp::binomial_interval(flipped, m, 0.999);
      const double share = s.detector.image_errors_for(s.object_id).symmetric_label_share;
      CHECK(ci.lower <= share);
      CHECK(ci.upper >= share);
      if (s.object_id == 10) CHECK(share > 0.1);  // the eggbox: enough to make paper-unit's coverage collapse
    } else {
      CHECK(s.symmetry.trivial());
      CHECK(flipped == 0);
    }
  }
}

TEST_CASE("fitted LM-O replica: every object's calibrated coverage in its band at eps 0.1 and 0.3",
          "[evaluation][statistics]") {
  // The replica's detector is fitted to the paper's paper-unit figures (replica.hpp); the calibrated
  // rules are not, and must keep their guarantees on it, object by object: 3 seeds x 8 objects x
  // (200 calibration, 300 test) per eps, each split checked on its own.
  const std::uint64_t base = cp_test::seed_from_test_name();
  for (std::size_t tenths : {std::size_t(1), std::size_t(3)}) {
    cp_eval::EvaluationOptions o;
    o.epsilon = double(tenths) / 10.0;
    o.methods = {Method::PaperUnit, Method::OursPoseConformal, Method::OursJoint, Method::OursJointProduct};
    for (std::uint64_t i = 0; i < 3; ++i) {
      const auto splits = ev::make_lmo_replica(base + 11 * tenths + i, 200, 300);
      const cp_eval::EvaluationResult r = cp_eval::evaluate("lmo", splits, o);
      for (std::size_t s = 0; s < r.splits.size(); ++s) {
        INFO("eps = " << o.epsilon << ", " << r.splits[s].name << ", seed " << i);
        const auto& cal = r.splits[s].calibration;
        const std::size_t m = r.splits[s].test_images, n = r.splits[s].calibration_images;
        const cp::MethodSummary pc = r.summary(s, Method::OursPoseConformal);
        const auto& jq = cal.pose_tangent->joint.quantile;
        const auto& pq = cal.pose_tangent->joint_product.quantile;
        check_split_consistent({count_of(pc.eta_kpt, m), m, cal.keypoints(true).mahalanobis.rank, n});
        check_split_consistent({count_of(r.summary(s, Method::PaperUnit).eta_kpt, m), m,
                                cal.keypoints(false).paper_det.rank, n});
        check_split_consistent({covered_or_out(pc.eta_R, pc.out_R, m), m, cal.pose_euler->rotation.rank, n}, true);
        check_split_consistent({covered_or_out(pc.eta_t, pc.out_t, m), m, cal.pose_euler->translation.rank, n}, true);
        check_split_consistent({count_of(r.summary(s, Method::OursJoint).eta_pose, m), m, jq.rank, jq.n}, true);
        check_split_consistent({count_of(r.summary(s, Method::OursJointProduct).eta_pose, m), m, pq.rank, pq.n}, true);
      }
    }
  }
}

TEST_CASE("symmetric objects: coverage in the band with symmetry handling at eps 0.1 and 0.3, regions blow up without",
          "[evaluation][symmetry][statistics]") {
  const std::uint64_t base = cp_test::seed_from_test_name();
  for (std::size_t tenths : {std::size_t(1), std::size_t(3)}) {
    INFO("eps = " << tenths << "/10");
    cp_eval::EvaluationOptions on;
    on.epsilon = double(tenths) / 10.0;
    on.methods = {Method::PaperUnit, Method::OursPoseConformal, Method::OursJoint, Method::OursJointProduct};
    on.symmetry = cp_eval::SymmetryHandling::On;
    cp_eval::EvaluationOptions off = on;
    off.symmetry = cp_eval::SymmetryHandling::Off;
    std::vector<SplitCount> kpt, kpt_paper, pose_R, pose_t, joint, joint_product, kpt_off;
    // 16 seeds x 2 objects x (600 calibration, 600 test): the pooled bands stay under 0.03.
    for (std::uint64_t i = 0; i < 16; ++i) {
      const auto splits = lmo_symmetric(base + 17 * tenths + i, 600, 600);
      const cp_eval::EvaluationResult r = cp_eval::evaluate("lmo", splits, on);
      const cp_eval::EvaluationResult r_off = cp_eval::evaluate("lmo", splits, off);
      for (std::size_t s = 0; s < r.splits.size(); ++s) {
        INFO(r.splits[s].name);
        const auto& cal = r.splits[s].calibration;
        const std::size_t m = r.splits[s].test_images, n = r.splits[s].calibration_images;
        CHECK(r.splits[s].symmetries == 2);
        const cp_eval::KeypointCalibration& k = cal.keypoints(true);
        REQUIRE(k.mahalanobis.rank == rank_for_tenths(n, tenths));
        REQUIRE(cal.pose_euler->rotation.rank == rank_for_tenths(n, tenths));
        const auto& jq = cal.pose_tangent->joint.quantile;
        const auto& pq = cal.pose_tangent->joint_product.quantile;
        REQUIRE(jq.rank == rank_for_tenths(jq.n, tenths));
        REQUIRE(pq.rank == rank_for_tenths(pq.n, tenths));
        const cp::MethodSummary pc = r.summary(s, Method::OursPoseConformal);
        kpt.push_back({count_of(pc.eta_kpt, m), m, k.mahalanobis.rank, n});
        kpt_paper.push_back({count_of(r.summary(s, Method::PaperUnit).eta_kpt, m), m, k.paper_det.rank, n});
        pose_R.push_back({covered_or_out(pc.eta_R, pc.out_R, m), m, cal.pose_euler->rotation.rank, n});
        pose_t.push_back({covered_or_out(pc.eta_t, pc.out_t, m), m, cal.pose_euler->translation.rank, n});
        joint.push_back({count_of(r.summary(s, Method::OursJoint).eta_pose, m), m, jq.rank, jq.n});
        joint_product.push_back({count_of(r.summary(s, Method::OursJointProduct).eta_pose, m), m, pq.rank, pq.n});
        // Off: conformal calibration still reaches its level on the keypoints. Where more than eps
        // of the images follow the flip (the eggbox at eps 0.1) it does so by widening the regions
        // to the flip distance, and the pose regions then pass the volume threshold.
        const cp::MethodSummary pc_off = r_off.summary(s, Method::OursPoseConformal);
        const auto& cal_off = r_off.splits[s].calibration;
        kpt_off.push_back({count_of(pc_off.eta_kpt, m), m, cal_off.keypoints(false).mahalanobis.rank, n});
        if (splits[s].detector.image_errors_for(splits[s].object_id).symmetric_label_share > on.epsilon + 0.05) {
          CHECK(pc_off.mean_radius_px > 1.5 * pc.mean_radius_px);
          CHECK(pc_off.out_R > pc.out_R + m / 10);
        }
      }
    }
    for (const auto* pool : {&kpt, &kpt_paper, &kpt_off})
      for (const auto& c : *pool) check_split_consistent(c);
    for (const auto* pool : {&pose_R, &pose_t, &joint, &joint_product})
      for (const auto& c : *pool) check_split_consistent(c, true);
    check_pooled(kpt);
    check_pooled(kpt_paper);
    const char* names[] = {"pose-conformal eta_R", "pose-conformal eta_t", "joint eta_pose", "joint-product eta_pose"};
    int k = 0;
    for (const auto* pool : {&pose_R, &pose_t, &joint, &joint_product}) {
      INFO(names[k++]);
      check_pooled(*pool, true);
    }
  }
}
