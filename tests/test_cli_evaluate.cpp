// The conformal-pose tool's `evaluate` subcommand: its --out files (results.json and the SVG
// figures), the Markdown on stdout, and the all-or-nothing writer: a failure forced at every write
// step (test hook CONFORMAL_POSE_TEST_FAIL_WRITE_STEP, examples/evaluation/report.hpp) must leave the
// old files byte for byte and nothing new, with exit 2, one error line and an empty stdout.
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include <catch2/catch.hpp>
#include <nlohmann/json.hpp>

#ifdef CONFORMAL_POSE_CLI

#include "cli_util.hpp"
#include "temp_dir.hpp"

namespace fs = std::filesystem;
using nlohmann::json;
using cp_test::run_cli;

namespace {

// The smallest evaluation, run once per write step below: the SPEED replica at its minimum of 12
// images (2 per fold) and the cheapest method, about 0.02 s (LM-O always simulates 200 calibration
// images per object: 0.7 s even with --test-per-object 1).
const char* const kSmallArgs = "evaluate --dataset speed --images 12 --methods paper-unit";
const std::vector<std::string> kOutFiles = {"results.json", "cdf_V_R.svg", "box_V_t.svg", "coverage_vs_eps.svg"};

using cp_test::TempDir;

/// Sets an environment variable for the scope (the tool inherits it through std::system).
struct ScopedEnv {
  std::string name;
  ScopedEnv(const std::string& n, const std::string& value) : name(n) { setenv(n.c_str(), value.c_str(), 1); }
  ~ScopedEnv() { unsetenv(name.c_str()); }
};

std::string read_file(const fs::path& p) {
  std::ifstream f(p, std::ios::binary);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}
void write_file(const fs::path& p, const std::string& content) { std::ofstream(p, std::ios::binary) << content; }

/// Every entry of `dir` (recursively; directories as "name/"), with the content of each file.
std::map<std::string, std::string> snapshot(const fs::path& dir) {
  std::map<std::string, std::string> s;
  for (const auto& e : fs::recursive_directory_iterator(dir)) {
    const std::string rel = fs::relative(e.path(), dir).string();
    if (e.is_directory())
      s[rel + "/"] = "";
    else
      s[rel] = read_file(e.path());
  }
  return s;
}

std::string names(const std::map<std::string, std::string>& s) {
  std::string out;
  for (const auto& kv : s) out += kv.first + " ";
  return out;
}

std::size_t count_lines(const std::string& s) {
  std::size_t n = 0;
  for (char c : s) n += c == '\n';
  return n;
}

/// exit 2, nothing on stdout, exactly one error line, the last one on stderr (evaluate's progress
/// lines may precede it), holding `needle`.
void require_evaluate_error(const cp_test::CliRun& r, const std::string& needle) {
  INFO("exit " << r.exit_code << "\nstderr:\n" << r.err << "stdout:\n" << r.out);
  REQUIRE(r.exit_code == 2);
  REQUIRE(r.out.empty());
  REQUIRE(!r.err.empty());
  REQUIRE(r.err.back() == '\n');
  const std::size_t last = r.err.rfind('\n', r.err.size() - 2);
  const std::string line = r.err.substr(last == std::string::npos ? 0 : last + 1);
  REQUIRE(line.rfind("conformal-pose: error: ", 0) == 0);
  REQUIRE(line.find(needle) != std::string::npos);
  std::size_t error_lines = 0;
  for (std::size_t p = r.err.find("conformal-pose: error:"); p != std::string::npos;
       p = r.err.find("conformal-pose: error:", p + 1))
    ++error_lines;
  REQUIRE(error_lines == 1);
}

/// The old files of an earlier run, with contents no evaluation writes, plus an unrelated file.
std::map<std::string, std::string> plant_old_files(const fs::path& dir, const std::vector<std::string>& which) {
  fs::create_directories(dir);
  for (const std::string& f : which) write_file(dir / f, "OLD " + f + " from an earlier run\n");
  write_file(dir / "notes.txt", "not ours\n");
  return snapshot(dir);
}

}  // namespace

TEST_CASE("evaluate --out: results.json with the methods, the SVG figures, the Markdown table", "[cli][evaluate]") {
  TempDir tmp("new/out");  // two directory levels that do not exist yet
  const auto r = run_cli("evaluate --dataset lmo --test-per-object 2 --methods paper-unit,ours-pose-conformal --out " +
                             tmp.path.string(),
                         "");
  INFO("stderr:\n" << r.err);
  REQUIRE(r.exit_code == 0);
  // stdout: the Markdown report and nothing else.
  REQUIRE(r.out.rfind("## LM-O replica, eps = 0.1", 0) == 0);
  REQUIRE(r.out.find("| method | Acc % |") != std::string::npos);
  REQUIRE(r.out.find("| paper-unit | ") != std::string::npos);
  REQUIRE(r.out.find("| ours-pose-conformal | ") != std::string::npos);
  REQUIRE(r.out.find("### ours-pose-conformal per object") != std::string::npos);
  REQUIRE(r.out.find("conformal-pose: error") == std::string::npos);

  // Exactly the four files, no temporary or backup left.
  const auto files = snapshot(tmp.path);
  REQUIRE(names(files) == "box_V_t.svg cdf_V_R.svg coverage_vs_eps.svg results.json ");
  const json j = json::parse(files.at("results.json"));
  REQUIRE(j["dataset"] == "lmo");
  REQUIRE(j["epsilon"].get<double>() == Approx(0.1));
  REQUIRE(j["simulated_detector"] == true);
  REQUIRE(j["methods"].size() == 2);
  for (const char* m : {"paper-unit", "ours-pose-conformal"}) {
    INFO(m);
    REQUIRE(j["methods"].contains(m));
    const json& mean = j["methods"][m]["mean"];
    for (const char* k : {"acc", "eta_kpt", "mean_radius_px", "eta_R", "eta_t", "eta_R_tangent", "V_R_1e3deg3",
                          "V_t_1e-3m3", "out_R", "out_t", "instances", "us_per_instance"})
      REQUIRE(mean.contains(k));
    REQUIRE(mean["acc"].get<double>() >= 0.0);
    REQUIRE(mean["acc"].get<double>() <= 1.0);
    REQUIRE(j["methods"][m]["per_object"].size() >= 2);
    std::size_t instances = 0;
    for (const auto& kv : j["methods"][m]["per_object"].items()) instances += kv.value()["instances"].get<std::size_t>();
    REQUIRE(instances == 2 * j["methods"][m]["per_object"].size());  // --test-per-object 2
  }
  for (const char* svg : {"cdf_V_R.svg", "box_V_t.svg", "coverage_vs_eps.svg"}) {
    INFO(svg);
    REQUIRE(files.at(svg).find("<svg") != std::string::npos);
    REQUIRE(files.at(svg).find("</svg>") != std::string::npos);
  }
}

TEST_CASE("evaluate --out: a failure at any write step keeps every old file and leaves nothing new", "[cli][evaluate]") {
  // All four old files exist: steps = 4 temporary writes + 4 backups + 4 final renames.
  TempDir tmp("out");
  const auto before = plant_old_files(tmp.path, kOutFiles);
  const int steps = 12;
  const std::string args = std::string(kSmallArgs) + " --out " + tmp.path.string();
  for (int k = 1; k <= steps; ++k) {
    INFO("CONFORMAL_POSE_TEST_FAIL_WRITE_STEP=" << k);
    const ScopedEnv env("CONFORMAL_POSE_TEST_FAIL_WRITE_STEP", std::to_string(k));
    const auto r = run_cli(args, "");
    require_evaluate_error(r, "--out: ");
    REQUIRE(r.err.find("failure injected at write step " + std::to_string(k) + " ") != std::string::npos);
    REQUIRE(r.err.find("no file was changed") != std::string::npos);
    const auto after = snapshot(tmp.path);
    INFO("before: " << names(before) << "\nafter: " << names(after));
    REQUIRE(after == before);
  }
  // One step beyond the last: no failure, every old file replaced, the unrelated one kept.
  const ScopedEnv env("CONFORMAL_POSE_TEST_FAIL_WRITE_STEP", std::to_string(steps + 1));
  const auto r = run_cli(args, "");
  INFO("stderr:\n" << r.err);
  REQUIRE(r.exit_code == 0);
  REQUIRE(r.out.find("| paper-unit | ") != std::string::npos);
  const auto after = snapshot(tmp.path);
  REQUIRE(names(after) == names(before));
  REQUIRE(after.at("notes.txt") == before.at("notes.txt"));
  for (const std::string& f : kOutFiles) {
    INFO(f);
    REQUIRE(after.at(f) != before.at(f));
  }
  REQUIRE(json::parse(after.at("results.json"))["methods"].contains("paper-unit"));
}

TEST_CASE("evaluate --out: with some or no old files, a failure removes the new ones again", "[cli][evaluate]") {
  // b old files: steps = 4 temporary writes + b backups + 4 final renames.
  const std::vector<std::vector<std::string>> configurations = {{"cdf_V_R.svg", "coverage_vs_eps.svg"}, {}};
  for (const auto& old : configurations) {
    TempDir tmp("out");
    const auto before = plant_old_files(tmp.path, old);
    const int steps = 8 + static_cast<int>(old.size());
    const std::string args = std::string(kSmallArgs) + " --out " + tmp.path.string();
    for (int k = 1; k <= steps; ++k) {
      INFO(old.size() << " old files, CONFORMAL_POSE_TEST_FAIL_WRITE_STEP=" << k);
      const ScopedEnv env("CONFORMAL_POSE_TEST_FAIL_WRITE_STEP", std::to_string(k));
      const auto r = run_cli(args, "");
      require_evaluate_error(r, "failure injected at write step " + std::to_string(k) + " ");
      const auto after = snapshot(tmp.path);
      INFO("before: " << names(before) << "\nafter: " << names(after));
      REQUIRE(after == before);
    }
    const ScopedEnv env("CONFORMAL_POSE_TEST_FAIL_WRITE_STEP", std::to_string(steps + 1));
    const auto r = run_cli(args, "");
    INFO("stderr:\n" << r.err);
    REQUIRE(r.exit_code == 0);
    const auto after = snapshot(tmp.path);
    REQUIRE(names(after) == "box_V_t.svg cdf_V_R.svg coverage_vs_eps.svg notes.txt results.json ");
    REQUIRE(after.at("notes.txt") == before.at("notes.txt"));
    for (const std::string& f : old) REQUIRE(after.at(f) != before.at(f));
  }
}

TEST_CASE("evaluate --out: a directory where an SVG goes is an error before anything is written", "[cli][evaluate]") {
  TempDir tmp("out");
  plant_old_files(tmp.path, {"results.json", "cdf_V_R.svg", "coverage_vs_eps.svg"});
  fs::create_directories(tmp.path / "box_V_t.svg");
  write_file(tmp.path / "box_V_t.svg" / "inside.txt", "inside\n");
  const auto before = snapshot(tmp.path);
  const auto r = run_cli(std::string(kSmallArgs) + " --out " + tmp.path.string(), "");
  require_evaluate_error(r, "box_V_t.svg");
  REQUIRE(r.err.find("is not a regular file") != std::string::npos);
  REQUIRE(count_lines(r.err) == 1);  // checked before the evaluation: not even a progress line
  REQUIRE(snapshot(tmp.path) == before);
}

TEST_CASE("evaluate --out: a directory that cannot be created, and none left behind on failure", "[cli][evaluate]") {
  TempDir tmp("out");
  fs::create_directories(tmp.path);
  write_file(tmp.path / "file", "x\n");
  // A path through a regular file.
  const auto r = run_cli(std::string(kSmallArgs) + " --out " + (tmp.path / "file" / "sub").string(), "");
  require_evaluate_error(r, "--out: cannot create directory");
  REQUIRE(count_lines(r.err) == 1);
  // A new directory whose write fails is removed again, with its new parent.
  const ScopedEnv env("CONFORMAL_POSE_TEST_FAIL_WRITE_STEP", "2");
  const auto f = run_cli(std::string(kSmallArgs) + " --out " + (tmp.path / "a" / "b").string(), "");
  require_evaluate_error(f, "failure injected at write step 2 ");
  REQUIRE(names(snapshot(tmp.path)) == "file ");
}

TEST_CASE("evaluate --detector: DetectorModel fields by name, refused by name when unknown, and --figures off",
          "[cli][evaluate]") {
  TempDir tmp;
  const fs::path file = tmp.path / "detector.json";
  const std::string base = "evaluate --dataset speed --images 60 --methods paper-unit --detector " + file.string();
  const auto run = [&](const std::string& model, const std::string& extra = "") {
    write_file(file, model);
    return run_cli(base + extra, "");
  };
  // --figures off: results.json alone.
  const fs::path out = tmp.path / "out";
  write_file(file, "{}");
  const auto plain = run_cli(base + " --out " + out.string() + " --figures off", "");
  INFO(plain.err);
  REQUIRE(plain.exit_code == 0);
  REQUIRE(names(snapshot(out)) == "results.json ");
  const json j = json::parse(read_file(out / "results.json"));
  REQUIRE(j["paper"]["mean"]["eta_t"].get<double>() == Approx(0.8669));  // the paper's SPEED row
  // An override reaches the simulation and the printed model; `{}` is the fitted model itself.
  const auto model_block = [](const std::string& md) {
    const std::size_t a = md.find("Simulated detector (DetectorModel):");
    return a == std::string::npos ? std::string() : md.substr(a, md.find("### Mean") - a);
  };
  const auto fitted = run_cli("evaluate --dataset speed --images 60 --methods paper-unit --out " +
                                  (tmp.path / "fitted").string() + " --figures off",
                              "");
  REQUIRE(fitted.exit_code == 0);
  REQUIRE(!model_block(fitted.out).empty());
  CHECK(model_block(plain.out) == model_block(fitted.out));
  const json jf = json::parse(read_file(tmp.path / "fitted/results.json"));
  CHECK(jf["methods"]["paper-unit"]["mean"]["eta_R"] == j["methods"]["paper-unit"]["mean"]["eta_R"]);
  const auto wider = run(R"({"sigma_median_px": 5, "image_errors": {"rotation_deg": 0}})");
  REQUIRE(wider.exit_code == 0);
  CHECK(wider.out.find("sigma_median_px = 5") != std::string::npos);
  const std::size_t line = wider.out.find("\nimage_errors = ");
  REQUIRE(line != std::string::npos);
  CHECK(wider.out.substr(line, wider.out.find('\n', line + 1) - line).find(", rotation_deg 0,") != std::string::npos);
  CHECK(model_block(wider.out) != model_block(fitted.out));
  // Bad files name the key.
  require_evaluate_error(run(R"({"sigma_mediam_px": 5})"), "sigma_mediam_px: unknown key (a DetectorModel field: ");
  require_evaluate_error(run(R"({"image_errors": {"offset": 1}})"), "image_errors.offset: unknown key (offset_px, ");
  require_evaluate_error(run(R"({"image_errors_per_object": {"ape": {}}})"),
                         "image_errors_per_object.ape: the key must be an object id");
  require_evaluate_error(run(R"({"image_errors": {"symmetric_label_share": 2}})"),
                         "DetectorModel.image_errors.symmetric_label_share must be in [0, 1]");
  require_evaluate_error(run(R"({"occluded_min": 1.5})"), "occluded_min: expected an integer");
  require_evaluate_error(run("[1]"), "expected a JSON object of DetectorModel fields");
  require_evaluate_error(run("{"), "--detector " + file.string() + ": not valid JSON");
  require_evaluate_error(run_cli("evaluate --dataset speed --images 60 --figures off", ""), "--figures: only with --out");
  require_evaluate_error(run_cli("evaluate --dataset speed --detector /nonexistent/d.json", ""),
                         "--detector: cannot open '/nonexistent/d.json'");
  require_evaluate_error(run_cli("evaluate --dataset speed --symmetry maybe", ""),
                         "--symmetry: 'maybe' is not one of except-paper|on|off");
}

TEST_CASE("evaluate --symmetry: paper-unit without symmetry handling by default, the other methods with it",
          "[cli][evaluate]") {
  TempDir tmp;
  std::map<std::string, json> r;
  for (const char* mode : {"except-paper", "on", "off"}) {
    const fs::path out = tmp.path / mode;
    const auto run = run_cli("evaluate --dataset lmo --test-per-object 40 --methods paper-unit,ours-pose-conformal "
                             "--figures off --symmetry " + std::string(mode) + " --out " + out.string(),
                             "");
    INFO(run.err);
    REQUIRE(run.exit_code == 0);
    r[mode] = json::parse(read_file(out / "results.json"));
    CHECK(r[mode]["symmetry"] == mode);
  }
  // Per object and method, without the timing (the one figure that may differ between runs).
  const auto at = [&](const char* mode, const char* method, const char* object) {
    json m = r[mode]["methods"][method]["per_object"][object];
    m.erase("us_per_instance");
    return m;
  };
  const auto egg = [&](const char* mode, const char* method) { return at(mode, method, "eggbox"); };
  CHECK(egg("except-paper", "paper-unit") == egg("off", "paper-unit"));
  CHECK(egg("except-paper", "ours-pose-conformal") == egg("on", "ours-pose-conformal"));
  CHECK(egg("on", "paper-unit") != egg("off", "paper-unit"));
  // Objects without symmetries are the same under every mode.
  CHECK(at("on", "paper-unit", "ape") == at("off", "paper-unit", "ape"));
}

#else

TEST_CASE("evaluate: CONFORMAL_POSE_CLI is not defined for this test", "[cli][evaluate]") {
  FAIL("tests/CMakeLists.txt defines CONFORMAL_POSE_CLI for the test_cli* tests; it did not here");
}

#endif
