// conformal-pose evaluate: the paper's tables (docs/design.md 2.10, 3, 4) on the seeded LM-O / SPEED
// replicas or on a BOP dataset with the user's predictions, every method side by side on the same test
// instances. Markdown on stdout, progress on stderr, results.json and SVG figures in --out DIR and the
// BOP results CSV in --bop-results FILE (all written all-or-nothing).
#include <algorithm>
#include <chrono>
#include <cmath>
#include <optional>
#include <filesystem>
#include <iomanip>
#include <iostream>
#include <sstream>
#include <string>
#include <system_error>
#include <vector>

#include "../evaluation/bop_reader.hpp"
#include "../evaluation/bop_writer.hpp"
#include "../evaluation/methods.hpp"
#include "../evaluation/report.hpp"
#include "../evaluation/svg.hpp"
#include "cli_bop.hpp"
#include "cli_common.hpp"
#include "cli_detector.hpp"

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
         "         [--methods " + methods + "] [--symmetry except-paper|on|off]\n"
         "         [--detector FILE.json] [--figures on|off]\n"
         "  conformal-pose evaluate --bop DIR --keypoints FILE [--keypoints-key KEY] --predictions FILE.jsonl\n"
         "         [--split test] [--calibration-fraction F | --calibration-scenes S1,S2] [--seed S]\n"
         "         [--epsilon E] [--methods ...] [--symmetry except-paper|on|off] [--out DIR] [--bop-results FILE.csv]";
}

namespace {

std::string bop_instances_report(const cp_eval::bop::Dataset& d) {
  std::ostringstream o;
  o << "### Instances\n\n" << d.scenes << " scenes, " << d.images << " images, " << d.gt_instances
    << " ground-truth instances, " << d.predictions << " predictions. Split: " << d.split_rule << ".\n\n"
    << "| obj_id | calibration | test | symmetries | predictions without ground truth | ground truth without prediction |\n"
    << "|---|---:|---:|---:|---:|---:|\n";
  for (std::size_t i = 0; i < d.objects.size(); ++i) {
    const auto& c = d.objects[i];
    const std::string sym = i < d.splits.size() ? std::to_string(d.splits[i].symmetry.size()) : "-";
    o << "| " << c.obj_id << " | " << c.calibration << " | " << c.test << " | " << sym << " | "
      << c.predictions_without_gt << " | " << c.gt_without_prediction << " |\n";
  }
  o << "\nUnmatched: " << d.predictions_without_gt() << " predictions without ground truth, " << d.gt_without_prediction()
    << " ground-truth instances of the predicted objects without a prediction; " << d.gt_of_unpredicted_objects
    << " ground-truth instances of objects without any prediction are not evaluated.\n\n";
  return o.str();
}

}  // namespace

int run_evaluate(int argc, char** argv) {
  const Args args(argc, argv, 1,
                  with_bop_options({"dataset", "epsilon", "out", "seed", "test-per-object", "images", "methods", "symmetry",
                                    "bop-results", "detector", "figures"}));
  const bool bop_mode = args.has("bop");
  if (bop_mode && args.has("dataset")) throw CliError("--dataset: not with --bop (the data come from the BOP folder)");
  if (!bop_mode && !args.has("dataset")) throw CliError("--dataset: missing (lmo|speed), or --bop DIR");
  for (const char* o : kBopOptions)
    if (!bop_mode && args.has(o)) throw CliError("--" + std::string(o) + ": only with --bop");
  if (!bop_mode && args.has("bop-results")) throw CliError("--bop-results: only with --bop");
  if (bop_mode)
    for (const char* o : {"test-per-object", "images", "detector"})
      if (args.has(o)) throw CliError("--" + std::string(o) + ": only with --dataset (a replica)");
  const double eps = epsilon_option(args);
  const long seed = args.integer("seed", 1);
  if (seed < 0) throw CliError("--seed: must be a non-negative integer, got " + args.get("seed", ""));
  cp_eval::EvaluationOptions opt;
  opt.epsilon = eps;
  opt.seed = static_cast<std::uint64_t>(seed);
  opt.methods = methods_option(args);
  opt.symmetry = symmetry_option(args);
  opt.threads = 2;
  opt.progress = [](const std::string& line) { std::cerr << line << std::endl; };

  std::string dataset;
  long test_per_object = 0, images = 0;
  const long folds = conformal_pose::evaluation::kSpeedFolds;
  cp_eval::bop::ReadOptions bop_options;
  std::optional<conformal_pose::evaluation::DetectorModel> detector;
  if (!bop_mode) {
    dataset = args.choice("dataset", "lmo", {"lmo", "speed"});
    if (dataset == "lmo" && args.has("images")) throw CliError("--images: only with --dataset speed");
    if (dataset == "speed" && args.has("test-per-object")) throw CliError("--test-per-object: only with --dataset lmo");
    test_per_object = args.integer("test-per-object", conformal_pose::evaluation::kLmoTestPerObject);
    if (test_per_object < 1 || test_per_object > kMaxTestPerObject)
      throw CliError("--test-per-object: must be an integer in [1, 100000], got " + args.get("test-per-object", ""));
    images = args.integer("images", conformal_pose::evaluation::kSpeedImages);
    if (images < 2 * folds || images > kMaxImages || images % folds != 0)
      throw CliError("--images: must be a multiple of 6 in [12, 1200000], got " + args.get("images", ""));
    if (args.has("detector")) {
      const std::string file = args.get("detector", "");
      detector = detector_model(parse_json(read_file(file, "--detector"), "--detector " + file), file,
                                dataset == "lmo" ? conformal_pose::evaluation::DetectorModel::lmo()
                                                 : conformal_pose::evaluation::DetectorModel::speed());
    }
  } else {
    bop_options = bop_read_options(args, opt.seed);
    dataset = bop_dataset_name(bop_options);
  }

  std::filesystem::path out_dir;
  std::vector<std::filesystem::path> out_files;
  std::filesystem::path csv_file;
  CreatedDirectories created;
  if (args.has("figures") && !args.has("out")) throw CliError("--figures: only with --out");
  // --figures off: results.json alone, without the coverage sweep the figures need (fast reruns).
  const bool figures = args.choice("figures", "on", {"on", "off"}) == "on";
  if (args.has("out")) {
    out_dir = args.get("out", "");
    if (out_dir.empty()) throw CliError("--out: empty directory name");
    out_files.push_back(out_dir / "results.json");
    if (figures)
      for (const char* name : {"cdf_V_R.svg", "box_V_t.svg", "coverage_vs_eps.svg"}) out_files.push_back(out_dir / name);
  }
  if (args.has("bop-results")) {
    csv_file = args.get("bop-results", "");
    if (csv_file.empty() || csv_file.filename().empty()) throw CliError("--bop-results: expected a file name");
    for (const auto& f : out_files)
      if (std::filesystem::weakly_canonical(f) == std::filesystem::weakly_canonical(csv_file))
        throw CliError("--bop-results: '" + csv_file.string() + "' is one of --out's files");
  }

  // --out's directories appear only once the input is known good (a replica needs no reading; a BOP
  // dataset must first be read and checked), and before the computation.
  const auto prepare_outputs = [&] {
    if (!out_dir.empty()) {
      created.create(out_dir);
      // Fail before the computation when a destination cannot take a file (e.g. a directory named
      // like one of them); write_files_atomically checks again when it writes.
      try {
        cp_eval::check_destinations(out_files);
      } catch (const std::exception& e) {
        throw CliError("--out: " + std::string(e.what()));
      }
    }
    if (!csv_file.empty()) {
      try {
        cp_eval::check_destinations({csv_file});
      } catch (const std::exception& e) {
        throw CliError("--bop-results: " + std::string(e.what()));
      }
    }
  };
  const auto t0 = std::chrono::steady_clock::now();
  std::vector<conformal_pose::evaluation::EvaluationSplit> splits;
  cp_eval::bop::Dataset bop_data;
  if (!bop_mode) {
    prepare_outputs();
    namespace ev = conformal_pose::evaluation;
    splits = dataset == "lmo" ? ev::make_lmo_replica(opt.seed, ev::kLmoCalibrationPerObject, static_cast<int>(test_per_object),
                                                     detector.value_or(ev::DetectorModel::lmo()))
                              : ev::make_speed_replica(opt.seed, static_cast<int>(images), static_cast<int>(folds),
                                                       detector.value_or(ev::DetectorModel::speed()));
    std::cerr << "[" << dataset << "] replica of " << splits.size() << " splits simulated (" << std::fixed
              << std::setprecision(1) << std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count()
              << " s)" << std::endl;
  } else {
    bop_data = cp_eval::bop::read_dataset(bop_options);
    if (bop_data.splits.empty())
      throw CliError("--predictions: no prediction matched a ground-truth instance (" +
                     std::to_string(bop_data.predictions) + " predictions)");
    check_calibration_sizes(bop_data.splits, eps, opt.methods);
    splits = bop_data.splits;
    prepare_outputs();
    std::cerr << "[" << dataset << "] " << splits.size() << " objects read; split: " << bop_data.split_rule << "; "
              << bop_data.predictions_without_gt() << " predictions without ground truth, "
              << bop_data.gt_without_prediction() << " ground-truth instances without a prediction" << std::endl;
  }

  const cp_eval::EvaluationResult result = cp_eval::evaluate(dataset, splits, opt);
  // The symmetric splits once more with symmetry handling on and off for every deterministic
  // method, to show what it buys.
  std::optional<cp_eval::EvaluationResult> with_symmetry, without_symmetry;
  if (opt.symmetry != cp_eval::SymmetryHandling::Off) {
    std::vector<conformal_pose::evaluation::EvaluationSplit> symmetric;
    std::vector<std::size_t> symmetric_index;
    for (std::size_t i = 0; i < splits.size(); ++i)
      if (!splits[i].symmetry.trivial()) {
        symmetric.push_back(splits[i]);
        symmetric_index.push_back(i);
      }
    cp_eval::EvaluationOptions both = opt;
    both.methods.clear();
    for (cp_eval::Method m : opt.methods)
      if (m != cp_eval::Method::Ransag && m != cp_eval::Method::MonteCarlo) both.methods.push_back(m);
    both.progress = nullptr;
    if (!symmetric.empty() && !both.methods.empty()) {
      if (opt.symmetry == cp_eval::SymmetryHandling::On) {
        // The main run already has handling on, and a deterministic method's result on a split does
        // not depend on the other splits.
        with_symmetry = cp_eval::select(result, symmetric_index, both.methods);
      } else {
        both.symmetry = cp_eval::SymmetryHandling::On;
        with_symmetry = cp_eval::evaluate(dataset, symmetric, both);
      }
      both.symmetry = cp_eval::SymmetryHandling::Off;
      without_symmetry = cp_eval::evaluate(dataset, symmetric, both);
    }
  }

  std::vector<std::pair<std::filesystem::path, std::string>> files;
  if (!out_dir.empty()) {
    files = {{out_files[0], cp_eval::results_json(result).dump(2) + "\n"}};
    if (figures) {
      const std::vector<cp_eval::CoveragePoint> sweep = cp_eval::coverage_sweep(dataset, splits, opt);
      files.emplace_back(out_files[1], cp_eval::svg::cdf_rotation_volume(result));
      files.emplace_back(out_files[2], cp_eval::svg::box_translation_volume(result));
      files.emplace_back(out_files[3], cp_eval::svg::coverage_vs_epsilon(sweep, dataset, opt.seed, result.simulated));
    }
  }
  std::size_t csv_rows = 0, csv_failed = 0;
  if (!csv_file.empty()) {
    const cp_eval::bop::ResultsCsv csv = cp_eval::bop::results_csv(splits, opt);
    csv_rows = csv.rows;
    csv_failed = csv.failed;
    files.emplace_back(csv_file, csv.text);
  }
  if (!files.empty()) {
    try {
      cp_eval::write_files_atomically(files);
    } catch (const std::exception& e) {
      throw CliError(std::string(out_dir.empty() ? "--bop-results: " : "--out: ") + e.what());
    }
    created.keep();
  }
  const double total = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::cout << cp_eval::markdown_report(result);
  if (without_symmetry) std::cout << cp_eval::symmetry_comparison(*with_symmetry, *without_symmetry);
  if (bop_mode) std::cout << bop_instances_report(bop_data);
  std::cerr << "[" << dataset << "] done in " << std::fixed << std::setprecision(1) << total << " s"
            << (out_dir.empty() ? std::string()
                                : ", wrote " + out_dir.string() + "/results.json" + (figures ? " and 3 SVG figures" : ""))
            << (csv_file.empty() ? std::string()
                                 : ", wrote " + csv_file.string() + " (" + std::to_string(csv_rows) + " poses, " +
                                       std::to_string(csv_failed) + " failed estimates left out)")
            << std::endl;
  return 0;
}

}  // namespace cp_cli
