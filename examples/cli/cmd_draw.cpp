// conformal-pose draw: an SVG picture of one test instance (examples/evaluation/draw.hpp): its
// keypoint regions, predicted and true keypoints, the estimated and true axes, and poses on the pose
// region's boundary, on the BOP image (embedded) or on a blank canvas of the camera's size.
#include <algorithm>
#include <array>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

#include "../evaluation/draw.hpp"
#include "../evaluation/report.hpp"
#include "cli_bop.hpp"
#include "cli_common.hpp"

namespace cp_cli {

namespace {

constexpr long kMaxImage = 100000;

/// RFC 4648 base64 of a byte string (for a data: URI).
std::string base64(const std::string& bytes) {
  static const char* table = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string out;
  out.reserve((bytes.size() + 2) / 3 * 4);
  for (std::size_t i = 0; i < bytes.size(); i += 3) {
    const unsigned a = static_cast<unsigned char>(bytes[i]);
    const unsigned b = i + 1 < bytes.size() ? static_cast<unsigned char>(bytes[i + 1]) : 0u;
    const unsigned c = i + 2 < bytes.size() ? static_cast<unsigned char>(bytes[i + 2]) : 0u;
    const unsigned v = (a << 16) | (b << 8) | c;
    out += table[(v >> 18) & 63];
    out += table[(v >> 12) & 63];
    out += i + 1 < bytes.size() ? table[(v >> 6) & 63] : '=';
    out += i + 2 < bytes.size() ? table[v & 63] : '=';
  }
  return out;
}

/// The BOP image of (scene, image) as a data: URI: SPLIT/NNNNNN/rgb/NNNNNN.{png,jpg} or gray/;
/// empty when there is none (a blank canvas is drawn instead).
std::string background(const cp_eval::bop::ReadOptions& o, int scene, int im, std::string& used) {
  char scene_dir[16], name[16];
  std::snprintf(scene_dir, sizeof scene_dir, "%06d", scene);
  std::snprintf(name, sizeof name, "%06d", im);
  for (const char* folder : {"rgb", "gray"})
    for (const auto& [ext, mime] : {std::pair<const char*, const char*>{".png", "image/png"}, {".jpg", "image/jpeg"},
                                    {".jpeg", "image/jpeg"}}) {
      const std::filesystem::path p = o.dataset / o.split / scene_dir / folder / (std::string(name) + ext);
      std::error_code ec;
      if (!std::filesystem::is_regular_file(p, ec)) continue;
      std::ifstream f(p, std::ios::binary);
      std::ostringstream ss;
      ss << f.rdbuf();
      if (!f && !f.eof()) throw CliError(p.string() + ": cannot read the image");
      used = p.string();
      return std::string("data:") + mime + ";base64," + base64(ss.str());
    }
  return "";
}

/// "SCENE:IM:OBJ" -> the three ids.
std::array<int, 3> instance_key(const std::string& s) {
  std::array<int, 3> v{};
  std::stringstream ss(s);
  std::string item;
  int k = 0;
  while (std::getline(ss, item, ':')) {
    if (k == 3 || item.empty() || item.size() > 9 || item.find_first_not_of("0123456789") != std::string::npos)
      throw CliError("--instance: expected SCENE:IM:OBJ (three ids), got '" + s + "'");
    v[std::size_t(k++)] = std::stoi(item);
  }
  if (k != 3 || s.back() == ':') throw CliError("--instance: expected SCENE:IM:OBJ (three ids), got '" + s + "'");
  return v;
}

}  // namespace

std::string usage_draw() {
  return "draw --dataset lmo --object ID [--image K] --out FILE.svg [--method M] [--epsilon E] [--seed S] [--crop on|off]\n"
         "  conformal-pose draw --bop DIR --keypoints FILE [--keypoints-key KEY] --predictions FILE.jsonl\n"
         "         --instance SCENE:IM:OBJ --out FILE.svg [--split test] [--calibration-fraction F |\n"
         "         --calibration-scenes S1,S2] [--method M] [--epsilon E] [--seed S] [--symmetry except-paper|on|off] [--crop on|off]";
}

int run_draw(int argc, char** argv) {
  const Args args(argc, argv, 1,
                  with_bop_options({"dataset", "object", "image", "instance", "out", "method", "epsilon", "seed", "symmetry",
                                    "crop"}));
  const bool bop_mode = args.has("bop");
  if (bop_mode == args.has("dataset")) throw CliError(bop_mode ? "--dataset: not with --bop" : "--dataset lmo, or --bop DIR: missing");
  if (!args.has("out")) throw CliError("--out: missing (the SVG file to write)");
  const std::filesystem::path out = args.get("out", "");
  if (out.empty() || out.filename().empty()) throw CliError("--out: expected a file name");
  cp_eval::EvaluationOptions opt;
  opt.epsilon = epsilon_option(args);
  const long seed = args.integer("seed", 1);
  if (seed < 0) throw CliError("--seed: must be a non-negative integer, got " + args.get("seed", ""));
  opt.seed = static_cast<std::uint64_t>(seed);
  opt.symmetry = symmetry_option(args);
  std::vector<std::string> choices;
  for (cp_eval::Method m : cp_eval::all_methods())
    if (m != cp_eval::Method::Ransag && m != cp_eval::Method::MonteCarlo) choices.push_back(cp_eval::method_name(m));
  const cp_eval::Method method = *cp_eval::method_from_name(args.choice("method", "ours-joint", choices));
  opt.methods = {method};
  const bool crop = args.choice("crop", "off", {"on", "off"}) == "on";

  std::vector<conformal_pose::evaluation::EvaluationSplit> splits;
  std::size_t split_index = 0, instance = 0;
  std::string title, image_used;
  cp_eval::bop::ReadOptions bop_options;
  if (!bop_mode) {
    for (const char* o : kBopOptions)
      if (args.has(o)) throw CliError("--" + std::string(o) + ": only with --bop");
    if (args.has("instance")) throw CliError("--instance: only with --bop (the replica takes --object and --image)");
    args.choice("dataset", "lmo", {"lmo"});
    if (!args.has("object")) throw CliError("--object: missing (an LM-O object id)");
    const long object = args.integer("object", 0);
    const long image = args.integer("image", 0);
    if (image < 0 || image >= kMaxImage) throw CliError("--image: must be an integer in [0, 99999], got " + args.get("image", ""));
    splits = conformal_pose::evaluation::make_lmo_replica(opt.seed, conformal_pose::evaluation::kLmoCalibrationPerObject,
                                                          static_cast<int>(image) + 1);
    while (split_index < splits.size() && splits[split_index].object_id != object) ++split_index;
    if (split_index == splits.size())
      throw CliError("--object: " + args.get("object", "") + " is not an LM-O object (1 5 6 8 9 10 11 12)");
    instance = static_cast<std::size_t>(image);
    title = "LM-O replica (SIMULATED detector), " + splits[split_index].name + ", test image " + std::to_string(image) +
            ", seed " + std::to_string(seed);
  } else {
    for (const char* o : {"object", "image"})
      if (args.has(o)) throw CliError("--" + std::string(o) + ": only with --dataset (BOP takes --instance)");
    if (!args.has("instance")) throw CliError("--instance: missing (SCENE:IM:OBJ of a test instance)");
    const std::array<int, 3> key = instance_key(args.get("instance", ""));
    bop_options = bop_read_options(args, opt.seed);
    cp_eval::bop::Dataset d = cp_eval::bop::read_dataset(bop_options);
    while (split_index < d.splits.size() && d.splits[split_index].object_id != key[2]) ++split_index;
    if (split_index == d.splits.size())
      throw CliError("--instance: obj " + std::to_string(key[2]) + " has no matched prediction in " +
                     bop_options.predictions.string());
    const auto& sp = d.splits[split_index];
    const auto find = [&](const std::vector<conformal_pose::evaluation::EvaluationInstance>& part) {
      return std::find_if(part.begin(), part.end(), [&](const auto& im) { return im.scene_id == key[0] && im.im_id == key[1]; });
    };
    if (find(sp.test) == sp.test.end())
      throw CliError("--instance: " + args.get("instance", "") +
                     (find(sp.calibration) != sp.calibration.end()
                          ? " is a calibration instance; draw a test one (or choose the calibration set otherwise)"
                          : " has no matched prediction"));
    instance = static_cast<std::size_t>(find(sp.test) - sp.test.begin());
    check_calibration_sizes({sp}, opt.epsilon, opt.methods);
    title = bop_dataset_name(bop_options) + ", scene " + std::to_string(key[0]) + " image " + std::to_string(key[1]) +
            " obj " + std::to_string(key[2]);
    splits = std::move(d.splits);
  }
  const auto& split = splits[split_index];
  const std::string href = bop_mode ? background(bop_options, split.test[instance].scene_id, split.test[instance].im_id, image_used) : "";
  const cp_eval::SplitCalibration c = cp_eval::impl::calibrate_split(split, opt);
  const cp_eval::draw::InstancePicture pic =
      cp_eval::draw::instance_svg(split, split.test[instance], c, method, opt, href, title, crop);
  try {
    cp_eval::write_files_atomically({{out, pic.svg}});
  } catch (const std::exception& e) {
    throw CliError("--out: " + std::string(e.what()));
  }
  std::cerr << "draw: wrote " << out.string() << " (" << title << "; " << cp_eval::method_name(method) << ": "
            << pic.verdict
            << ", " << pic.boundary_poses << " poses on the boundary; background "
            << (image_used.empty() ? "blank" : image_used) << ")" << std::endl;
  return 0;
}

}  // namespace cp_cli
