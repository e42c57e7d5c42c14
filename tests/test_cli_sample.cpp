// The conformal-pose tool's `sample` subcommand (RANSAG + hulls): output contract, reproducibility,
// agreement with the library, and the error contract (exit 2, one line naming the field).
#include <cmath>
#include <string>
#include <vector>

#include <Eigen/Geometry>  // test_util.hpp uses Eigen::Quaterniond
#include <catch2/catch.hpp>
#include <nlohmann/json.hpp>

#include "test_util.hpp"

#ifdef CONFORMAL_POSE_CLI

#include "cli_util.hpp"
#include "conformal_pose/baselines/ransag.hpp"
#include "data_util.hpp"

using nlohmann::json;
using cp_test::require_cli_error;
using cp_test::run_cli;

namespace {

// A synthetic balls input: 9 points of a 0.1 m cube at 1 m, 3 px balls around noisy projections.
json balls_input(std::mt19937_64& rng, double radius = 3.0) {
  const conformal_pose::PinholeCamera<double> cam = cp_test::linemod_camera();
  const cp_test::Scene s = cp_test::random_scene(rng, 9, cam);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  json pts = json::array(), balls = json::array();
  for (std::size_t n = 0; n < s.points_obj.size(); ++n) {
    pts.push_back({s.points_obj[n](0), s.points_obj[n](1), s.points_obj[n](2)});
    const Eigen::Vector2d c = s.keypoints[n] + 0.3 * radius * Eigen::Vector2d(u(rng), u(rng));
    balls.push_back({{"center_px", {c(0), c(1)}}, {"radius_px", radius}});
  }
  const Eigen::Matrix3d K = cam.K();
  json Kj = json::array();
  for (int r = 0; r < 3; ++r) Kj.push_back({K(r, 0), K(r, 1), K(r, 2)});
  return json{{"camera_K", Kj}, {"keypoints_3d_m", pts}, {"keypoint_balls", balls}};
}

std::vector<std::string> keys_of(const nlohmann::ordered_json& o) {
  std::vector<std::string> k;
  for (auto it = o.begin(); it != o.end(); ++it) k.push_back(it.key());
  return k;
}

}  // namespace

TEST_CASE("sample: output fields, reproducible, equal to the library's RANSAG", "[cli][sample]") {
  auto rng = cp_test::rng_for_test();
  const json in = balls_input(rng);
  const auto r = run_cli("sample --trials 2000 --seed 7", in.dump());
  INFO(r.err);
  REQUIRE(r.exit_code == 0);
  REQUIRE(r.err.empty());
  const auto out = nlohmann::ordered_json::parse(r.out);
  REQUIRE(keys_of(out) == std::vector<std::string>{"trials", "valid", "average_pose", "rotation_hull_volume_deg3",
                                                   "translation_hull_volume_m3", "microseconds"});
  REQUIRE(keys_of(out["average_pose"]) == std::vector<std::string>{"R", "t_m"});
  REQUIRE(out["trials"] == 2000);
  REQUIRE(out["valid"].get<int>() >= 4);
  REQUIRE(out["rotation_hull_volume_deg3"].get<double>() > 0.0);
  REQUIRE(out["translation_hull_volume_m3"].get<double>() > 0.0);
  REQUIRE(out["microseconds"].get<double>() > 0.0);

  // The library on the same input and seed gives the same numbers.
  using namespace conformal_pose;
  Eigen::Matrix3d K;
  for (int i = 0; i < 9; ++i) K(i / 3, i % 3) = in["camera_K"][i / 3][i % 3].get<double>();
  std::vector<Eigen::Vector3d> pts;
  for (const auto& p : in["keypoints_3d_m"]) pts.emplace_back(p[0].get<double>(), p[1].get<double>(), p[2].get<double>());
  KeypointRegions<double> regions;
  for (const auto& b : in["keypoint_balls"])
    regions.push_back(KeypointRegion<double>::ball(
        Eigen::Vector2d(b["center_px"][0].get<double>(), b["center_px"][1].get<double>()), b["radius_px"].get<double>()));
  RansagOptions o;
  o.trials = 2000;
  o.seed = 7;
  const RansagResult lib = ransag(PinholeCamera<double>(K), pts, regions, o);
  const RansagRegion reg = ransag_region(lib);
  REQUIRE(out["valid"].get<std::size_t>() == lib.valid);
  for (int i = 0; i < 3; ++i) {
    REQUIRE(out["average_pose"]["t_m"][i].get<double>() == Approx(lib.average.t(i)).epsilon(1e-12));
    for (int j = 0; j < 3; ++j)
      REQUIRE(out["average_pose"]["R"][i][j].get<double>() == Approx(lib.average.R(i, j)).margin(1e-12));
  }
  REQUIRE(out["rotation_hull_volume_deg3"].get<double>() == Approx(*reg.rotation_volume_deg3()).epsilon(1e-12));
  REQUIRE(out["translation_hull_volume_m3"].get<double>() == Approx(*reg.translation_volume_m3()).epsilon(1e-12));

  // Same seed, same answer; another seed, another answer.
  const auto again = nlohmann::ordered_json::parse(run_cli("sample --trials 2000 --seed 7", in.dump()).out);
  REQUIRE(again["average_pose"] == out["average_pose"]);
  REQUIRE(again["valid"] == out["valid"]);
  const auto other = nlohmann::ordered_json::parse(run_cli("sample --trials 2000 --seed 8", in.dump()).out);
  REQUIRE(other["average_pose"]["t_m"] != out["average_pose"]["t_m"]);
  // Defaults: 5000 trials.
  const auto def = nlohmann::ordered_json::parse(run_cli("sample", in.dump()).out);
  REQUIRE(def["trials"] == 5000);
}

TEST_CASE("sample: no valid sample exits 2, few samples give null volumes", "[cli][sample]") {
  auto rng = cp_test::rng_for_test();
  json in = balls_input(rng);
  // Move one ball far from where the others put it: no pose satisfies all regions.
  in["keypoint_balls"][0]["center_px"][0] = in["keypoint_balls"][0]["center_px"][0].get<double>() + 300.0;
  const auto r = run_cli("sample --trials 300", in.dump());
  require_cli_error(r, "sample: RANSAG: no valid sample: no P3P solution of 300 trials lies in all keypoint regions");
  REQUIRE(r.err.find("degenerate") == std::string::npos);  // P3P had solutions: the regions are to blame
  // A single trial keeps at most 4 poses (none: exit 2 as above); fewer than 4 give null volumes.
  // Seeds until one keeps 1..3 poses.
  const json wide = balls_input(rng, 20.0);
  bool few_seen = false;
  for (int seed = 0; seed < 64 && !few_seen; ++seed) {
    const auto one_run = run_cli("sample --trials 1 --seed " + std::to_string(seed), wide.dump());
    INFO("seed " << seed << ": " << one_run.err);
    if (one_run.exit_code != 0) {
      require_cli_error(one_run, "sample: RANSAG: no valid sample: no P3P solution of 1 trials");
      continue;
    }
    const json one = json::parse(one_run.out);
    REQUIRE(one["trials"] == 1);
    REQUIRE(one["valid"].get<int>() >= 1);
    REQUIRE(one["valid"].get<int>() <= 4);
    REQUIRE(one["average_pose"].is_object());
    if (one["valid"].get<int>() < 4) {
      REQUIRE(one["rotation_hull_volume_deg3"].is_null());
      REQUIRE(one["translation_hull_volume_m3"].is_null());
      few_seen = true;
    }
  }
  REQUIRE(few_seen);
}

TEST_CASE("sample: coincident or collinear object points exit 2 as region does", "[cli][sample]") {
  auto rng = cp_test::rng_for_test();
  const json good = balls_input(rng);
  const std::size_t n = good["keypoints_3d_m"].size();
  json same = good, line = good;
  for (std::size_t i = 0; i < n; ++i) {
    same["keypoints_3d_m"][i] = {0.01, -0.02, 0.03};
    const double s = 0.02 * static_cast<double>(i) - 0.05;
    line["keypoints_3d_m"][i] = {s, 0.5 * s + 0.01, -0.25 * s};
  }
  for (const json* in : {&same, &line}) {
    const bool coincident = in == &same;
    INFO((coincident ? "coincident" : "collinear"));
    // region: the pipeline's EPnP initialisation refuses the geometry.
    const auto reg = run_cli("region", in->dump());
    require_cli_error(reg, "pose region: initialization: degenerate geometry");
    // sample: the same form (what: algorithm: status: reason) and the same diagnosis.
    const auto r = run_cli("sample --trials 200", in->dump());
    require_cli_error(r, "conformal-pose: error: sample: RANSAG: no valid sample: ");
    REQUIRE(r.err.find("degenerate geometry") != std::string::npos);
    REQUIRE(r.err.rfind("conformal-pose: error: ", 0) == 0);
  }
}

TEST_CASE("sample: bad input exits 2 with one line naming the field", "[cli][sample]") {
  auto rng = cp_test::rng_for_test();
  const json good = balls_input(rng);
  require_cli_error(run_cli("sample --trials 0", good.dump()), "--trials");
  require_cli_error(run_cli("sample --trials -5", good.dump()), "--trials");
  require_cli_error(run_cli("sample --trials 10000001", good.dump()), "--trials");
  require_cli_error(run_cli("sample --trials 2.5", good.dump()), "--trials");
  require_cli_error(run_cli("sample --trials abc", good.dump()), "--trials");
  require_cli_error(run_cli("sample --seed -1", good.dump()), "--seed");
  require_cli_error(run_cli("sample --seed x", good.dump()), "--seed");
  require_cli_error(run_cli("sample --quantile 2", good.dump()), "--quantile");
  require_cli_error(run_cli("sample", ""), "stdin");
  require_cli_error(run_cli("sample", "{not json"), "stdin");

  json j = good;
  j.erase("keypoint_balls");
  require_cli_error(run_cli("sample", j.dump()), "keypoint_balls");
  j = good;
  j.erase("camera_K");
  require_cli_error(run_cli("sample", j.dump()), "camera_K");
  j = good;
  j["keypoint_balls"][2]["radius_px"] = -1.0;
  require_cli_error(run_cli("sample", j.dump()), "keypoint_balls[2].radius_px");
  j = good;
  j["keypoint_balls"][1].erase("center_px");
  require_cli_error(run_cli("sample", j.dump()), "keypoint_balls[1].center_px");
  j = good;
  j["keypoint_balls"].erase(8);
  require_cli_error(run_cli("sample", j.dump()), "keypoint_balls");
  j = good;
  j["keypoints_3d_m"][0][1] = "a";
  require_cli_error(run_cli("sample", j.dump()), "keypoints_3d_m[0][1]");
  j = good;
  j["keypoints_3d_m"] = json::array({{0, 0, 0}, {1, 0, 0}, {0, 1, 0}});
  require_cli_error(run_cli("sample", j.dump()), "keypoints_3d_m");
}

TEST_CASE("sample: the real duck instance", "[cli][sample]") {
  const std::string text = cp_test::read_data("lmo_duck_purse_instance.json");
  const auto r = run_cli("sample --trials 5000 --seed 0", text);
  INFO(r.err);
  REQUIRE(r.exit_code == 0);
  const json out = json::parse(r.out);
  REQUIRE(out["trials"] == 5000);
  REQUIRE(out["valid"].get<int>() > 100);
  REQUIRE(out["rotation_hull_volume_deg3"].get<double>() > 0.0);
  // The baseline's own average pose is within a few degrees of ours: same algorithm, other draws.
  const json in = json::parse(text);
  Eigen::Matrix3d Ra, Rb;
  for (int i = 0; i < 9; ++i) {
    Ra(i / 3, i % 3) = out["average_pose"]["R"][i / 3][i % 3].get<double>();
    Rb(i / 3, i % 3) = in["baseline_average_pose"]["R"][i / 3][i % 3].get<double>();
  }
  REQUIRE(conformal_pose::rotation_angle(Ra, Rb) * 57.29577951308232 < 5.0);
}

#else

TEST_CASE("sample: CONFORMAL_POSE_CLI is not defined for this test", "[cli][sample]") {
  FAIL("tests/CMakeLists.txt defines CONFORMAL_POSE_CLI for test_cli only; extend that rule to test_cli_sample");
}

#endif
