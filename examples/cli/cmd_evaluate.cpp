// conformal-pose evaluate: the paper's tables (docs/design.md 2.10, 3, 4) on the seeded LM-O / SPEED replicas,
// every method side by side on the same test instances. Markdown on stdout, progress on stderr,
// results.json and SVG figures in --out DIR (written all-or-nothing).
#include <chrono>
#include <filesystem>
#include <iomanip>
#include <iostream>
#include <sstream>
#include <string>
#include <system_error>
#include <vector>

#include "../evaluation/methods.hpp"
#include "../evaluation/report.hpp"
#include "../evaluation/svg.hpp"
#include "cli_common.hpp"

namespace cp_cli {

namespace {

constexpr long kMaxTestPerObject = 100000;
constexpr long kMaxImages = 1200000;

std::vector<cp_eval::Method> methods_option(const Args& a) {
  if (!a.has("methods")) return cp_eval::all_methods();
  const std::string list = a.get("methods", "");
  std::vector<cp_eval::Method> out;
  std::string known;
  for (cp_eval::Method m : cp_eval::all_methods()) known += (known.empty() ? "" : ",") + std::string(cp_eval::method_name(m));
  std::stringstream ss(list);
  std::string name;
  while (std::getline(ss, name, ',')) {
    const auto m = cp_eval::method_from_name(name);
    if (!m) throw CliError("--methods: '" + name + "' is not one of " + known);
    for (cp_eval::Method x : out)
      if (x == *m) throw CliError("--methods: '" + name + "' given twice");
    if ((*m == cp_eval::Method::Ransag || *m == cp_eval::Method::MonteCarlo) && !cp_eval::have_baselines())
      throw CliError("--methods: '" + name + "' needs the sampling baselines (qhull), which this build lacks");
    out.push_back(*m);
  }
  if (out.empty() || list.back() == ',') throw CliError("--methods: expected a comma-separated list of " + known);
  return out;
}

/// `--out DIR` and the missing directories above it, created now and removed again (when still
/// empty) unless keep() is called: a failed evaluate leaves no new directory behind either.
class CreatedDirectories {
 public:
  CreatedDirectories() = default;
  CreatedDirectories(const CreatedDirectories&) = delete;
  CreatedDirectories& operator=(const CreatedDirectories&) = delete;
  ~CreatedDirectories() {
    std::error_code ec;
    for (const auto& d : made_) std::filesystem::remove(d, ec);  // deepest first; only if empty
  }
  void create(const std::filesystem::path& dir) {
    std::error_code ec;
    for (std::filesystem::path p = dir; !p.empty(); p = p.parent_path()) {
      if (std::filesystem::symlink_status(p, ec).type() != std::filesystem::file_type::not_found) break;
      made_.push_back(p);
      if (p == p.parent_path()) break;
    }
    std::filesystem::create_directories(dir, ec);
    if (ec || !std::filesystem::is_directory(dir))
      throw CliError("--out: cannot create directory '" + dir.string() + "'" + (ec ? ": " + ec.message() : ""));
  }
  void keep() { made_.clear(); }

 private:
  std::vector<std::filesystem::path> made_;  // deepest first
};

}  // namespace

std::string usage_evaluate() {
  std::string methods;
  for (cp_eval::Method m : cp_eval::all_methods()) methods += (methods.empty() ? "" : ",") + std::string(cp_eval::method_name(m));
  return "evaluate --dataset lmo|speed [--epsilon E] [--out DIR] [--seed S] [--test-per-object K] [--images M]\n"
         "         [--methods " + methods + "]";
}

int run_evaluate(int argc, char** argv) {
  const Args args(argc, argv, 1, {"dataset", "epsilon", "out", "seed", "test-per-object", "images", "methods"});
  if (!args.has("dataset")) throw CliError("--dataset: missing (lmo|speed)");
  const std::string dataset = args.choice("dataset", "lmo", {"lmo", "speed"});
  const double eps = epsilon_option(args);
  const long seed = args.integer("seed", 1);
  if (seed < 0) throw CliError("--seed: must be a non-negative integer, got " + args.get("seed", ""));
  if (dataset == "lmo" && args.has("images")) throw CliError("--images: only with --dataset speed");
  if (dataset == "speed" && args.has("test-per-object")) throw CliError("--test-per-object: only with --dataset lmo");
  const long test_per_object = args.integer("test-per-object", conformal_pose::evaluation::kLmoTestPerObject);
  if (test_per_object < 1 || test_per_object > kMaxTestPerObject)
    throw CliError("--test-per-object: must be an integer in [1, 100000], got " + args.get("test-per-object", ""));
  const long folds = conformal_pose::evaluation::kSpeedFolds;
  const long images = args.integer("images", conformal_pose::evaluation::kSpeedImages);
  if (images < 2 * folds || images > kMaxImages || images % folds != 0)
    throw CliError("--images: must be a multiple of 6 in [12, 1200000], got " + args.get("images", ""));
  cp_eval::EvaluationOptions opt;
  opt.epsilon = eps;
  opt.seed = static_cast<std::uint64_t>(seed);
  opt.methods = methods_option(args);
  opt.threads = 2;
  opt.progress = [](const std::string& line) { std::cerr << line << std::endl; };

  std::filesystem::path out_dir;
  std::vector<std::filesystem::path> out_files;
  CreatedDirectories created;
  if (args.has("out")) {
    out_dir = args.get("out", "");
    if (out_dir.empty()) throw CliError("--out: empty directory name");
    created.create(out_dir);
    for (const char* name : {"results.json", "cdf_V_R.svg", "box_V_t.svg", "coverage_vs_eps.svg"})
      out_files.push_back(out_dir / name);
    // Fail before the computation when a destination cannot take a file (e.g. a directory named like
    // one of them); write_files_atomically checks again when it writes.
    try {
      cp_eval::check_destinations(out_files);
    } catch (const std::exception& e) {
      throw CliError("--out: " + std::string(e.what()));
    }
  }

  const auto t0 = std::chrono::steady_clock::now();
  const auto splits = dataset == "lmo"
                          ? conformal_pose::evaluation::make_lmo_replica(opt.seed, conformal_pose::evaluation::kLmoCalibrationPerObject,
                                                                          static_cast<int>(test_per_object))
                          : conformal_pose::evaluation::make_speed_replica(opt.seed, static_cast<int>(images),
                                                                            static_cast<int>(folds));
  std::cerr << "[" << dataset << "] replica of " << splits.size() << " splits simulated ("
            << std::fixed << std::setprecision(1)
            << std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() << " s)" << std::endl;
  const cp_eval::EvaluationResult result = cp_eval::evaluate(dataset, splits, opt);

  if (!out_dir.empty()) {
    const std::vector<cp_eval::CoveragePoint> sweep = cp_eval::coverage_sweep(dataset, splits, opt);
    try {
      cp_eval::write_files_atomically({
          {out_files[0], cp_eval::results_json(result).dump(2) + "\n"},
          {out_files[1], cp_eval::svg::cdf_rotation_volume(result)},
          {out_files[2], cp_eval::svg::box_translation_volume(result)},
          {out_files[3], cp_eval::svg::coverage_vs_epsilon(sweep, dataset, opt.seed)},
      });
    } catch (const std::exception& e) {
      throw CliError("--out: " + std::string(e.what()));
    }
    created.keep();
  }
  const double total = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::cout << cp_eval::markdown_report(result);
  std::cerr << "[" << dataset << "] done in " << std::fixed << std::setprecision(1) << total << " s"
            << (out_dir.empty() ? std::string() : ", wrote " + out_dir.string() + "/results.json and 3 SVG figures")
            << std::endl;
  return 0;
}

}  // namespace cp_cli
