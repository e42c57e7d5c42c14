// The options that read a BOP dataset (`--bop DIR --keypoints ... --predictions ...`), shared by
// `evaluate` and `draw`, and the check that every object can be calibrated.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <initializer_list>
#include <sstream>
#include <string>
#include <vector>

#include "../evaluation/bop_reader.hpp"
#include "../evaluation/methods.hpp"
#include "cli_common.hpp"

namespace cp_cli {

/// The reader's options besides --bop itself.
inline constexpr const char* kBopOptions[] = {"split", "keypoints", "keypoints-key", "predictions", "calibration-fraction",
                                              "calibration-scenes"};

/// --symmetry of `evaluate` and `draw`, from the evaluation's table of modes (default: the first).
inline cp_eval::SymmetryHandling symmetry_option(const Args& a) {
  std::vector<std::string> names;
  for (cp_eval::SymmetryHandling h : cp_eval::kSymmetryHandlings) names.push_back(cp_eval::symmetry_handling_name(h));
  return *cp_eval::symmetry_handling_from_name(a.choice("symmetry", names.front(), names));
}

/// `names` plus --bop and kBopOptions: what Args accepts for a command that reads BOP datasets.
inline std::vector<std::string> with_bop_options(std::initializer_list<const char*> names) {
  std::vector<std::string> out(names.begin(), names.end());
  out.push_back("bop");
  out.insert(out.end(), std::begin(kBopOptions), std::end(kBopOptions));
  return out;
}

/// "1,2,5" -> {1, 2, 5}: non-negative integers, none twice.
inline std::vector<int> scene_list(const Args& a) {
  const std::string list = a.get("calibration-scenes", "");
  std::vector<int> out;
  std::stringstream ss(list);
  std::string item;
  while (std::getline(ss, item, ',')) {
    if (item.empty() || item.size() > 9 || item.find_first_not_of("0123456789") != std::string::npos)
      throw CliError("--calibration-scenes: '" + item + "' is not a scene id");
    const int v = std::stoi(item);
    if (std::find(out.begin(), out.end(), v) != out.end())
      throw CliError("--calibration-scenes: scene " + item + " given twice");
    out.push_back(v);
  }
  if (out.empty() || list.back() == ',') throw CliError("--calibration-scenes: expected a comma-separated list of scene ids");
  return out;
}

/// The reader's options from --bop and kBopOptions (--bop must be given); `seed` draws the split.
inline cp_eval::bop::ReadOptions bop_read_options(const Args& args, std::uint64_t seed) {
  cp_eval::bop::ReadOptions o;
  o.dataset = args.get("bop", "");
  if (o.dataset.empty()) throw CliError("--bop: empty directory name");
  if (!args.has("keypoints")) throw CliError("--keypoints: missing (the objects' 3D keypoints, mm)");
  if (!args.has("predictions")) throw CliError("--predictions: missing (the detector's predictions, JSON Lines)");
  o.keypoints = args.get("keypoints", "");
  o.keypoints_key = args.get("keypoints-key", "");
  o.predictions = args.get("predictions", "");
  o.split = args.get("split", "test");
  if (o.split.empty() || o.split.find('/') != std::string::npos || o.split == "." || o.split == "..")
    throw CliError("--split: expected a folder name such as test, got '" + o.split + "'");
  if (args.has("calibration-fraction") && args.has("calibration-scenes"))
    throw CliError("--calibration-fraction: not with --calibration-scenes (one rule chooses the calibration set)");
  if (args.has("calibration-scenes")) o.calibration_scenes = scene_list(args);
  o.calibration_fraction = args.number("calibration-fraction", 0.2);
  if (!(o.calibration_fraction > 0.0 && o.calibration_fraction < 1.0))
    throw CliError("--calibration-fraction: must lie in (0, 1), got " + args.get("calibration-fraction", ""));
  o.seed = seed;
  return o;
}

/// The dataset's folder name, what the reports call the data.
inline std::string bop_dataset_name(const cp_eval::bop::ReadOptions& o) {
  const std::string name =
      o.dataset.filename().empty() ? o.dataset.parent_path().filename().string() : o.dataset.filename().string();
  return name.empty() ? "bop" : name;
}

/// A BOP split must calibrate every selected method: the keypoint quantile on all n calibration
/// instances, the joint rules on the n - floor(n / 2) not held out for their weights.
inline void check_calibration_sizes(const std::vector<conformal_pose::evaluation::EvaluationSplit>& splits, double eps,
                             const std::vector<cp_eval::Method>& methods) {
  bool joint = false;
  for (cp_eval::Method m : methods) joint = joint || m == cp_eval::Method::OursJoint || m == cp_eval::Method::OursJointProduct;
  const std::size_t need = conformal_pose::fewest_calibration_scores(eps);
  for (const auto& s : splits) {
    const std::size_t n = s.calibration.size(), usable = joint ? n - n / 2 : n;
    if (usable < need) {
      std::ostringstream o;
      o << "obj " << s.name << ": " << n << " calibration instances; eps = " << eps << " needs at least " << need
        << (joint ? " after the joint rules hold out half, so " + std::to_string(2 * need - 1) + " in all" : std::string())
        << " (use a larger --calibration-fraction, more --calibration-scenes or a larger --epsilon)";
      throw CliError(o.str());
    }
    if (s.test.empty()) throw CliError("obj " + s.name + ": no test instances (a smaller --calibration-fraction, or fewer --calibration-scenes)");
  }
}

}  // namespace cp_cli
