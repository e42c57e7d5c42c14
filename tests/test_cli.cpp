// The conformal-pose tool: JSON contract of docs/design.md section 4 and its error contract.
#include <nlohmann/json.hpp>
#include <random>

#include "cli_util.hpp"
#include "conformal_pose/calibration/conformal_quantile.hpp"
#include "conformal_pose/core/version.hpp"
#include "conformal_pose/pipeline/front_end.hpp"
#include "conformal_pose/scores/nonconformity_scores.hpp"
#include "test_util.hpp"

using nlohmann::json;
using cp_test::require_cli_error;
using cp_test::run_cli;

namespace {
json calibration_input(int n, std::mt19937_64& rng, std::vector<double>* mahalanobis_scores = nullptr) {
  std::normal_distribution<double> g(0.0, 1.0);
  json inst = json::array();
  for (int i = 0; i < n; ++i) {
    json preds = json::array(), gts = json::array();
    double worst = 0;
    for (int k = 0; k < 4; ++k) {
      const double sx = 2 + k, sy = 1 + 0.5 * k;
      const double ex = 1.2 * sx * g(rng), ey = 1.2 * sy * g(rng);
      preds.push_back({{"mean", {100.0 + k, 50.0}}, {"cov", {{sx * sx, 0.0}, {0.0, sy * sy}}}});
      gts.push_back({100.0 + k + ex, 50.0 + ey});
      worst = std::max(worst, std::sqrt(ex * ex / (sx * sx) + ey * ey / (sy * sy)));
    }
    if (mahalanobis_scores) mahalanobis_scores->push_back(worst);
    inst.push_back({{"keypoints_2d_gt", gts}, {"predictions", preds}});
  }
  return json{{"instances", inst}};
}
}  // namespace

TEST_CASE("calibrate: output fields and the quantile of a brute-force sort", "[cli]") {
  auto rng = cp_test::rng_for_test();
  std::vector<double> scores;
  const json in = calibration_input(49, rng, &scores);
  const auto r = run_cli("calibrate --epsilon 0.1 --score mahalanobis", in.dump());
  INFO(r.err);
  REQUIRE(r.exit_code == 0);
  REQUIRE(r.err.empty());
  const nlohmann::ordered_json out = nlohmann::ordered_json::parse(r.out);
  std::vector<std::string> keys;
  for (auto it = out.begin(); it != out.end(); ++it) keys.push_back(it.key());
  REQUIRE(keys == std::vector<std::string>{"epsilon", "score", "rule", "n", "rank", "quantile", "finite"});
  REQUIRE(out["n"] == 49);
  REQUIRE(out["rank"] == 45);  // ceil(50 * 0.9)
  std::sort(scores.begin(), scores.end());
  REQUIRE(out["quantile"].get<double>() == Approx(scores[44]).epsilon(1e-12));
  REQUIRE(out["finite"] == true);
  REQUIRE(out["rule"] == "exact");

  const auto paper = json::parse(run_cli("calibrate --epsilon 0.1 --rule paper --score paper-det", in.dump()).out);
  REQUIRE(paper["rank"] == 46);  // 49 - floor(4.9) + 1
  REQUIRE(paper["score"] == "paper-det");

  const auto inf = run_cli("calibrate --epsilon 0.01", in.dump());
  REQUIRE(inf.exit_code == 0);
  const json jo = json::parse(inf.out);
  REQUIRE(jo["quantile"].is_null());
  REQUIRE(jo["finite"] == false);
}

TEST_CASE("calibrate: bad input exits 2 with one line naming the field and no stdout", "[cli][errors]") {
  auto rng = cp_test::rng_for_test();
  const json good = calibration_input(5, rng);
  require_cli_error(run_cli("calibrate --epsilon 1.5", good.dump()), "--epsilon");
  require_cli_error(run_cli("calibrate --epsilon nan", good.dump()), "--epsilon");
  require_cli_error(run_cli("calibrate --score nope", good.dump()), "--score");
  require_cli_error(run_cli("calibrate --bogus 1", good.dump()), "--bogus");
  require_cli_error(run_cli("calibrate", "{not json"), "not valid JSON");
  require_cli_error(run_cli("calibrate", ""), "empty input");
  require_cli_error(run_cli("calibrate", "{}"), "instances: missing");
  require_cli_error(run_cli("calibrate", R"({"instances": []})"), "instances: empty");
  json j = good;
  j["instances"][2]["predictions"][1]["cov"] = {{1.0, 2.0}, {2.0, 1.0}};
  require_cli_error(run_cli("calibrate", j.dump()), "instances[2].predictions[1].cov");
  j = good;
  j["instances"][3]["keypoints_2d_gt"][0] = {1.0, "x"};
  require_cli_error(run_cli("calibrate", j.dump()), "instances[3].keypoints_2d_gt[0][1]");
  j = good;
  j["instances"][1]["keypoints_2d_gt"].erase(0);
  require_cli_error(run_cli("calibrate", j.dump()), "instances[1].keypoints_2d_gt");
  j = good;
  j["instances"][4]["predictions"].erase(0);
  j["instances"][4]["keypoints_2d_gt"].erase(0);
  require_cli_error(run_cli("calibrate", j.dump()), "instances[4].predictions");
  j = good;
  j["instances"][0]["predictions"][0].erase("mean");
  require_cli_error(run_cli("calibrate", j.dump()), "instances[0].predictions[0].mean: missing");
  require_cli_error(run_cli("calibrate", R"({"instances": [{"predictions": [{"mean": [1e999, 0], "cov": [[1,0],[0,1]]}], "keypoints_2d_gt": [[0,0]]}]})"),
                    "number overflow parsing '1e999'");
  require_cli_error(run_cli("nonsense", "{}"), "unknown command");
}

TEST_CASE("usage: --help, --version and CMD --help exit 0 on stdout, and list the library names", "[cli]") {
  namespace cp = conformal_pose;
  const auto help = run_cli("--help", "");
  REQUIRE(help.exit_code == 0);
  REQUIRE(help.err.empty());
  for (const std::string& names :
       {cp::enum_choices<cp::RegionRule>(), cp::enum_choices<cp::QuantileRule>(), cp::type_choices<cp::BuiltinScores>(),
        cp::type_choices<cp::BuiltinCharts>(), cp::type_choices<cp::BuiltinLosses>(), std::string("--huber-delta DELTA"),
        std::string("--cauchy-scale SCALE"), std::string("ours-joint-product")})
    CHECK(help.out.find(names) != std::string::npos);
  const auto version = run_cli("--version", "");
  REQUIRE(version.exit_code == 0);
  REQUIRE(version.out == std::string("conformal-pose ") + cp::kVersion + "\n");
  for (const char* cmd : {"calibrate", "region", "calibrate-pose", "sample", "evaluate"}) {
    INFO(cmd);
    const auto r = run_cli(std::string(cmd) + " --help", "");
    REQUIRE(r.exit_code == 0);
    REQUIRE(r.err.empty());
    REQUIRE(r.out.rfind(std::string("usage: conformal-pose ") + cmd + " ", 0) == 0);
    CHECK(help.out.find(r.out.substr(std::string("usage: conformal-pose ").size(), 20)) != std::string::npos);
  }
  const auto none = run_cli("", "");
  REQUIRE(none.exit_code == 2);
  REQUIRE(none.out.empty());
  REQUIRE(none.err.rfind("usage: conformal-pose", 0) == 0);
  require_cli_error(run_cli("region --help extra", "{}"), "unknown option --help");
}
