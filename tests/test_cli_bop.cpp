// `conformal-pose export-bop` and `evaluate --bop`: the replica written as a BOP dataset evaluates to
// the replica's own numbers; the BOP results CSV; the command-line errors (exit 2, one line, nothing
// written).
#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include <catch2/catch.hpp>
#include <nlohmann/json.hpp>

#ifdef CONFORMAL_POSE_CLI

#include "cli_util.hpp"
#include "temp_dir.hpp"
#include "test_util.hpp"

namespace fs = std::filesystem;
using nlohmann::json;
using cp_test::run_cli;

namespace {

using cp_test::TempDir;

std::string read_file(const fs::path& p) {
  std::ifstream f(p, std::ios::binary);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

/// exit 2, nothing on stdout, one error line last on stderr, holding `needle`.
void require_error(const cp_test::CliRun& r, const std::string& needle) {
  INFO("exit " << r.exit_code << "\nstderr:\n" << r.err << "stdout:\n" << r.out);
  REQUIRE(r.exit_code == 2);
  REQUIRE(r.out.empty());
  const std::size_t last = r.err.rfind('\n', r.err.size() - 2);
  const std::string line = r.err.substr(last == std::string::npos ? 0 : last + 1);
  REQUIRE(line.rfind("conformal-pose: error: ", 0) == 0);
  REQUIRE(line.find(needle) != std::string::npos);
}

std::string bop_args(const fs::path& d) {
  return "evaluate --bop " + d.string() + " --keypoints " + (d / "keypoints.json").string() + " --predictions " +
         (d / "predictions.jsonl").string();
}

const char* const kMethods = " --methods paper-unit,ours-pose-conformal,ours-joint,ours-joint-product";

}  // namespace

TEST_CASE("evaluate --bop on export-bop's dataset gives the replica's numbers", "[cli][bop]") {
  TempDir t;
  const fs::path d = t.path / "lmo-bop";
  const auto ex = run_cli("export-bop --out " + d.string() + " --objects 9,10 --calibration-per-object 200 --test-per-object 60", "");
  INFO(ex.err);
  REQUIRE(ex.exit_code == 0);
  REQUIRE(ex.out.empty());
  REQUIRE(fs::is_regular_file(d / "test/000002/scene_gt.json"));

  const auto bop = run_cli(bop_args(d) + " --calibration-scenes 1 --out " + (t.path / "bop-out").string() + kMethods +
                               " --bop-results " + (t.path / "poses.csv").string(),
                           "");
  INFO(bop.err);
  REQUIRE(bop.exit_code == 0);
  REQUIRE(bop.out.rfind("## lmo-bop, eps = 0.1: BOP dataset ", 0) == 0);
  REQUIRE(bop.out.find("| 10 | 200 | 60 | 2 | 0 | 0 |") != std::string::npos);
  REQUIRE(bop.out.find("### Symmetric objects: symmetry handling on and off") != std::string::npos);
  const auto rep = run_cli("evaluate --dataset lmo --test-per-object 60 --out " + (t.path / "rep-out").string() + kMethods, "");
  REQUIRE(rep.exit_code == 0);

  const json a = json::parse(read_file(t.path / "bop-out/results.json"));
  const json b = json::parse(read_file(t.path / "rep-out/results.json"));
  CHECK(a["simulated_detector"] == false);
  CHECK(a["symmetry"] == "except-paper");
  for (const auto& [method, m] : a["methods"].items()) {
    INFO(method);
    for (const auto& [bop_key, rep_key] : {std::pair<std::string, std::string>{"9", "duck"}, {"10", "eggbox"}}) {
      INFO(bop_key);
      const json& x = m["per_object"][bop_key];
      const json& y = b["methods"][method]["per_object"][rep_key];
      REQUIRE(x.size() == y.size());
      for (const auto& [k, v] : x.items()) {
        INFO(k);
        if (k == "us_per_instance") continue;
        if (v.is_null()) {
          CHECK(y[k].is_null());
        } else if (v.is_number_integer()) {
          CHECK(v == y[k]);
        } else {
          // The export keeps every value exactly but a few translations, which mm cannot hold to the bit.
          CHECK(std::abs(v.get<double>() - y[k].get<double>()) <= 1e-12 * std::max(1.0, std::abs(y[k].get<double>())));
        }
      }
    }
  }
  // The CSV: a header, one line per test instance, poses that match the Markdown's Acc (not checked
  // here: tests/test_bop.cpp reads them back against the estimator).
  const std::string csv = read_file(t.path / "poses.csv");
  REQUIRE(csv.rfind("scene_id,im_id,obj_id,score,R,t,time\n", 0) == 0);
  std::size_t lines = 0;
  for (char c : csv) lines += c == '\n';
  CHECK(lines == 1 + 120);
}

TEST_CASE("evaluate --bop: option and input errors write nothing", "[cli][bop][errors]") {
  TempDir t;
  const fs::path d = t.path / "ds";
  REQUIRE(run_cli("export-bop --out " + d.string() + " --calibration-per-object 12 --test-per-object 6", "").exit_code == 0);
  const fs::path out = t.path / "out";
  const std::string o = " --out " + out.string();
  require_error(run_cli(bop_args(d) + " --dataset lmo" + o, ""), "--dataset: not with --bop");
  require_error(run_cli("evaluate --dataset lmo --keypoints x.json" + o, ""), "--keypoints: only with --bop");
  require_error(run_cli("evaluate --bop " + d.string() + " --predictions p.jsonl" + o, ""), "--keypoints: missing");
  require_error(run_cli(bop_args(d) + " --calibration-scenes 1 --calibration-fraction 0.5" + o, ""),
                "--calibration-fraction: not with --calibration-scenes");
  require_error(run_cli(bop_args(d) + " --calibration-scenes 1,x" + o, ""), "--calibration-scenes: 'x' is not a scene id");
  require_error(run_cli(bop_args(d) + " --calibration-scenes 7" + o, ""), "scene 7 is not in");
  require_error(run_cli(bop_args(d) + " --calibration-fraction 1.5" + o, ""), "--calibration-fraction: must lie in (0, 1)");
  require_error(run_cli(bop_args(d) + " --symmetry maybe" + o, ""), "--symmetry: 'maybe' is not one of");
  // 12 calibration instances: enough for eps = 0.1 alone (9), not once the joint rules hold half out (17).
  require_error(run_cli(bop_args(d) + " --calibration-scenes 1" + o, ""),
                "obj 9: 12 calibration instances; eps = 0.1 needs at least 9 after the joint rules hold out half");
  CHECK(run_cli(bop_args(d) + " --calibration-scenes 1 --methods paper-unit,ours-pose-conformal" + o, "").exit_code == 0);
  fs::remove_all(out);
  // A bad file inside the dataset: named, and still nothing written.
  std::ofstream(d / "test/000001/scene_camera.json", std::ios::binary) << "{\"0\": {\"cam_K\": [1, 0, 0]}}";
  require_error(run_cli(bop_args(d) + " --calibration-scenes 1" + o, ""), "000001/scene_camera.json: \"0\".cam_K: expected 9 entries");
  require_error(run_cli(bop_args(d) + " --calibration-scenes 1 --bop-results " + (t.path / "nodir/x.csv").string(), ""),
                "000001/scene_camera.json");
  CHECK(!fs::exists(out));
  CHECK(!fs::exists(t.path / "nodir"));
}

TEST_CASE("export-bop writes a new folder whole, or nothing", "[cli][bop]") {
  TempDir t;
  const fs::path d = t.path / "ds";
  fs::create_directories(d);
  require_error(run_cli("export-bop --out " + d.string(), ""), "exists; export-bop writes a new folder only");
  require_error(run_cli("export-bop --out " + (t.path / "x/y").string(), ""), "is not a directory");
  require_error(run_cli("export-bop --out " + (t.path / "z").string() + " --objects 9,3", ""),
                "--objects: '3' is not an LM-O object id");
  require_error(run_cli("export-bop --out " + (t.path / "z").string() + " --test-per-object 0", ""),
                "--test-per-object: must be an integer in [1, 100000]");
  CHECK(!fs::exists(t.path / "z"));
  std::size_t entries = 0;
  for (const auto& e : fs::directory_iterator(t.path)) entries += e.path() != d;
  CHECK(entries == 0);  // no staging folder left behind
}

TEST_CASE("draw: one instance's regions, keypoints, axes and pose-region boundary as SVG", "[cli][draw]") {
  TempDir t;
  // The replica: a blank canvas of the camera's size, the eggbox's 9 keypoint ellipses, 36 poses on
  // the joint region's 6-D boundary (3 axes each).
  const auto r = run_cli("draw --dataset lmo --object 10 --image 6 --out " + (t.path / "replica.svg").string(), "");
  INFO(r.err);
  REQUIRE(r.exit_code == 0);
  REQUIRE(r.out.empty());
  const std::string svg = read_file(t.path / "replica.svg");
  CHECK(svg.find("width=\"640\" height=\"480\"") != std::string::npos);
  CHECK(cp_test::count_occurrences(svg, "<ellipse ") == 9);
  CHECK(cp_test::count_occurrences(svg, "<circle ") == 9);
  const std::string boundary = svg.substr(svg.find("<g id=\"pose-region-boundary\">"),
                                          svg.find("</g>", svg.find("pose-region-boundary")) - svg.find("<g id=\"pose-region-boundary\">"));
  CHECK(cp_test::count_occurrences(boundary, "<line ") == 36 * 3);
  CHECK(svg.find("ours-joint, eps 0.1") != std::string::npos);
  CHECK(svg.find("<image") == std::string::npos);
  CHECK(cp_test::count_occurrences(svg, "</svg>") == 1);
  CHECK(r.err.find("36 poses on the boundary; background blank") != std::string::npos);
  // --crop on: the instance's box, 640 px wide, inside the image.
  REQUIRE(run_cli("draw --dataset lmo --object 10 --image 6 --crop on --out " + (t.path / "crop.svg").string(), "").exit_code == 0);
  const std::string crop = read_file(t.path / "crop.svg");
  CHECK(crop.find("width=\"640\"") != std::string::npos);
  CHECK(crop.find("viewBox=\"0 0 640 480\"") == std::string::npos);
  CHECK(cp_test::count_occurrences(crop, "<ellipse ") == 9);
  // A block rule: 6 rotation and 6 translation extremes.
  REQUIRE(run_cli("draw --dataset lmo --object 9 --method ours-pose-conformal --out " + (t.path / "pc.svg").string(), "")
              .exit_code == 0);
  const std::string pc = read_file(t.path / "pc.svg");
  CHECK(cp_test::count_occurrences(pc.substr(0, pc.find("<g id=\"keypoint-regions\">")), "<line ") == 12 * 3);

  // BOP: the image of the instance, embedded.
  const fs::path d = t.path / "ds";
  REQUIRE(run_cli("export-bop --out " + d.string() + " --calibration-per-object 40 --test-per-object 5", "").exit_code == 0);
  fs::create_directories(d / "test/000002/rgb");
  std::ofstream(d / "test/000002/rgb/000003.png", std::ios::binary) << "hello";
  const std::string args = "draw --bop " + d.string() + " --keypoints " + (d / "keypoints.json").string() +
                           " --predictions " + (d / "predictions.jsonl").string() + " --calibration-scenes 1";
  const auto b = run_cli(args + " --instance 2:3:9 --out " + (t.path / "bop.svg").string(), "");
  INFO(b.err);
  REQUIRE(b.exit_code == 0);
  const std::string bsvg = read_file(t.path / "bop.svg");
  CHECK(bsvg.find("href=\"data:image/png;base64,aGVsbG8=\"") != std::string::npos);
  CHECK(bsvg.find("scene 2 image 3 obj 9") != std::string::npos);
  require_error(run_cli(args + " --instance 1:0:9 --out " + (t.path / "x.svg").string(), ""), "is a calibration instance");
  require_error(run_cli(args + " --instance 2:3 --out " + (t.path / "x.svg").string(), ""), "--instance: expected SCENE:IM:OBJ");
  require_error(run_cli(args + " --instance 2:3:5 --out " + (t.path / "x.svg").string(), ""), "obj 5 has no matched prediction");
  require_error(run_cli(args + " --instance 2:3:9 --method ransag-5000 --out " + (t.path / "x.svg").string(), ""),
                "--method: 'ransag-5000' is not one of");
  CHECK(!fs::exists(t.path / "x.svg"));
}

#else

TEST_CASE("evaluate --bop: CONFORMAL_POSE_CLI is not defined for this test", "[cli][bop]") {
  FAIL("tests/CMakeLists.txt defines CONFORMAL_POSE_CLI for the test_cli* tests; it did not here");
}

#endif
