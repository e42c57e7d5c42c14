/// @file
/// A BOP dataset and a detector's predictions, read into the evaluation's splits (one per object).
///
/// Not part of the library: the `evaluate --bop` subcommand and the tests include it. It reads
///  - DIR/camera.json (or the only DIR/camera_*.json): the image size;
///  - DIR/models/models_info.json (else the first DIR/models*/models_info.json): each object's
///    symmetries_discrete (4x4 row-major, translation mm) and symmetries_continuous (axis, offset mm);
///  - DIR/SPLIT/NNNNNN/scene_camera.json (cam_K per image), scene_gt.json (cam_R_m2c, cam_t_m2c mm,
///    obj_id per instance) and, when present, scene_gt_info.json (visib_fract);
///  - the keypoints file: obj_id strings mapped to lists of [x, y, z] mm (or, with a key, the object
///    under that key, as in data/semantic_keypoints_3d_mm.json);
///  - the predictions, JSON Lines: {"scene_id", "im_id", "obj_id", "keypoints_px": [[u, v], ...],
///    "covariances_px2": [[[a, b], [b, c]], ...], optional "gt_index"}.
///
/// A prediction is matched to the ground truth of its (scene_id, im_id, obj_id): by gt_index (its
/// position in the image's scene_gt list) when given, else the only instance of that object, else
/// greedily by the distance between the centroids of its keypoints and of the instance's projected
/// keypoints. Predictions left without a ground truth, and ground truths of a predicted object left
/// without a prediction, are counted and reported, never dropped silently.
///
/// Units: mm in the files, metres inside (x / 1000, which gives back the replica's metres exactly).
/// Every error names the file, the line (JSON Lines) or the key, and what is wrong; it is thrown as
/// conformal_pose::invalid_argument, before anything is evaluated.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <map>
#include <optional>
#include <set>
#include <sstream>
#include <string>
#include <tuple>
#include <utility>
#include <vector>

#include <Eigen/Core>
#include <nlohmann/json.hpp>

#include "conformal_pose/camera/pinhole.hpp"
#include "conformal_pose/core/common.hpp"
#include "conformal_pose/core/pose.hpp"
#include "conformal_pose/evaluation/replica.hpp"
#include "conformal_pose/keypoints/keypoint_gaussian.hpp"
#include "conformal_pose/rotation/so3.hpp"
#include "conformal_pose/rotation/symmetry.hpp"

namespace cp_eval {
namespace bop {

namespace cp = conformal_pose;
namespace ev = conformal_pose::evaluation;
namespace fs = std::filesystem;
using json = nlohmann::json;

/// What to read, and how to split it into calibration and test.
struct ReadOptions {
  fs::path dataset;             ///< the BOP dataset folder
  std::string split = "test";   ///< the split folder under it
  fs::path keypoints;           ///< the 3D keypoints file (mm)
  std::string keypoints_key;    ///< empty: the file maps obj_id strings; else the object under this key
  fs::path predictions;         ///< the detector's predictions, JSON Lines
  /// Share of each object's matched instances drawn (seeded) for calibration, in (0, 1); ignored
  /// when calibration_scenes is set.
  double calibration_fraction = 0.2;
  /// When not empty: the instances of these scenes calibrate, all others test.
  std::vector<int> calibration_scenes;
  std::uint64_t seed = 1;                 ///< the seed of the calibration draw
  cp::SymmetryOptions symmetry_options;   ///< the steps of continuous symmetries
  /// Largest orthonormality error accepted in cam_R_m2c (BOP stores 6 to 8 significant digits).
  double rotation_tolerance = 1e-5;
};

/// The match counts of one object.
struct ObjectCounts {
  int obj_id = 0;
  std::size_t calibration = 0, test = 0;
  std::size_t gt_without_prediction = 0;  ///< ground-truth instances of the object no prediction matched
  std::size_t predictions_without_gt = 0;  ///< predictions of the object no ground truth matched
};

/// The splits, one per predicted object (ascending obj_id), and what was left unmatched.
struct Dataset {
  std::vector<ev::EvaluationSplit> splits;
  std::vector<ObjectCounts> objects;  ///< in the order of splits
  std::size_t scenes = 0, images = 0, gt_instances = 0, predictions = 0;
  /// Ground-truth instances of objects without any prediction (not evaluated).
  std::size_t gt_of_unpredicted_objects = 0;
  std::string split_rule;  ///< how calibration and test were chosen, for the report
  std::size_t predictions_without_gt() const {
    std::size_t n = 0;
    for (const auto& o : objects) n += o.predictions_without_gt;
    return n;
  }
  std::size_t gt_without_prediction() const {
    std::size_t n = 0;
    for (const auto& o : objects) n += o.gt_without_prediction;
    return n;
  }
};

/// The id a BOP key names ("0", "12": decimal digits, at most nine), or nothing. The CLI's
/// `--detector` file keys its per-object entries the same way.
inline std::optional<int> id_from_key(const std::string& k) {
  if (k.empty() || k.size() > 9 || k.find_first_not_of("0123456789") != std::string::npos) return std::nullopt;
  return std::stoi(k);
}

namespace impl {

[[noreturn]] inline void fail(const std::string& where, const std::string& what) {
  throw cp::invalid_argument(where + ": " + what);
}

inline std::string read_text(const fs::path& path, const std::string& what) {
  std::error_code ec;
  if (!fs::is_regular_file(path, ec)) fail(path.string(), what + " is missing or not a regular file");
  std::ifstream in(path, std::ios::binary);
  if (!in) fail(path.string(), "cannot open " + what);
  std::ostringstream ss;
  ss << in.rdbuf();
  if (in.bad()) fail(path.string(), "cannot read " + what);
  return ss.str();
}

inline json read_json(const fs::path& path, const std::string& what) {
  const std::string text = read_text(path, what);
  try {
    return json::parse(text);
  } catch (const json::exception& e) {
    fail(path.string(), "not valid JSON (" + std::string(e.what()) + ")");
  }
}

/// Key paths inside a file: `file: "3"[1].cam_R_m2c`.
inline std::string key(const std::string& base, const std::string& k) { return base + "." + k; }
inline std::string item(const std::string& base, std::size_t i) { return base + "[" + std::to_string(i) + "]"; }

inline const json& member(const json& j, const char* k, const std::string& where) {
  if (!j.is_object()) fail(where, "expected an object");
  const auto it = j.find(k);
  if (it == j.end()) fail(key(where, k), "missing");
  return *it;
}
inline double number(const json& j, const std::string& where) {
  if (!j.is_number()) fail(where, "expected a number");
  const double v = j.get<double>();
  if (!std::isfinite(v)) fail(where, "not finite");
  return v;
}
inline int integer(const json& j, const std::string& where) {
  if (!j.is_number_integer()) fail(where, "expected an integer");
  const auto v = j.get<long long>();
  if (v < 0 || v > 2147483647LL) fail(where, "expected a non-negative 32-bit integer, got " + std::to_string(v));
  return static_cast<int>(v);
}
inline const json& array(const json& j, const std::string& where, std::size_t size = 0) {
  if (!j.is_array()) fail(where, "expected an array");
  if (size && j.size() != size)
    fail(where, "expected " + std::to_string(size) + " entries, got " + std::to_string(j.size()));
  return j;
}
inline std::vector<double> numbers(const json& j, const std::string& where, std::size_t size) {
  array(j, where, size);
  std::vector<double> v(size);
  for (std::size_t i = 0; i < size; ++i) v[i] = number(j[i], item(where, i));
  return v;
}
inline int id_key(const std::string& k, const std::string& where) {
  const std::optional<int> id = id_from_key(k);
  if (!id) fail(where, "key \"" + k + "\" is not a non-negative integer id");
  return *id;
}

inline Eigen::Vector2i image_size(const fs::path& dir) {
  fs::path file = dir / "camera.json";
  std::error_code ec;
  if (!fs::exists(file, ec)) {
    std::vector<fs::path> found;
    for (const auto& e : fs::directory_iterator(dir, ec))
      if (e.path().filename().string().rfind("camera_", 0) == 0 && e.path().extension() == ".json")
        found.push_back(e.path());
    if (found.size() != 1)
      fail(dir.string(), found.empty() ? "no camera.json (the image size)"
                                       : "no camera.json and several camera_*.json: which camera is meant?");
    file = found.front();
  }
  const json j = read_json(file, "the camera file");
  const std::string f = file.string();
  const int w = integer(member(j, "width", f), key(f, "width")), h = integer(member(j, "height", f), key(f, "height"));
  if (w < 2 || h < 2) fail(f, "width and height must be at least 2");
  return Eigen::Vector2i(w, h);
}

inline fs::path models_info_path(const fs::path& dir) {
  std::error_code ec;
  if (fs::is_regular_file(dir / "models" / "models_info.json", ec)) return dir / "models" / "models_info.json";
  std::vector<fs::path> found;
  for (const auto& e : fs::directory_iterator(dir, ec))
    if (e.is_directory() && e.path().filename().string().rfind("models", 0) == 0 &&
        fs::is_regular_file(e.path() / "models_info.json", ec))
      found.push_back(e.path() / "models_info.json");
  if (found.empty()) fail(dir.string(), "no models*/models_info.json (the objects' symmetries)");
  std::sort(found.begin(), found.end());
  return found.front();
}

/// The symmetry group of one object's models_info entry (mm -> m).
inline cp::SymmetryGroup symmetry_group(const json& info, const std::string& where, const cp::SymmetryOptions& options) {
  std::vector<cp::Pose<double>> discrete;
  std::vector<cp::ContinuousSymmetry> continuous;
  if (!info.is_object()) fail(where, "expected an object");
  if (const auto it = info.find("symmetries_discrete"); it != info.end()) {
    const std::string w = key(where, "symmetries_discrete");
    array(*it, w);
    for (std::size_t k = 0; k < it->size(); ++k) {
      const std::vector<double> v = numbers((*it)[k], item(w, k), 16);
      Eigen::Matrix4d M;
      for (int r = 0; r < 4; ++r)
        for (int c = 0; c < 4; ++c) M(r, c) = v[std::size_t(4 * r + c)];
      M.topRightCorner<3, 1>() /= 1000.0;
      discrete.push_back(cp::symmetry_from_matrix(M, item(w, k)));
    }
  }
  if (const auto it = info.find("symmetries_continuous"); it != info.end()) {
    const std::string w = key(where, "symmetries_continuous");
    array(*it, w);
    for (std::size_t k = 0; k < it->size(); ++k) {
      const std::string wk = item(w, k);
      const std::vector<double> axis = numbers(member((*it)[k], "axis", wk), key(wk, "axis"), 3);
      const std::vector<double> offset = numbers(member((*it)[k], "offset", wk), key(wk, "offset"), 3);
      cp::ContinuousSymmetry c;
      c.axis = Eigen::Vector3d(axis[0], axis[1], axis[2]);
      c.offset_m = Eigen::Vector3d(offset[0], offset[1], offset[2]) / 1000.0;
      if (!(c.axis.norm() > 0.0)) fail(key(wk, "axis"), "is zero");
      continuous.push_back(c);
    }
  }
  try {
    return cp::SymmetryGroup(discrete, continuous, options);
  } catch (const cp::invalid_argument& e) {
    fail(where, e.what());
  }
}

/// obj_id -> keypoints (m), from the keypoints file.
inline std::map<int, std::vector<Eigen::Vector3d>> keypoints(const fs::path& path, const std::string& key_name) {
  const json all = read_json(path, "the keypoints file");
  const std::string f = path.string();
  const json* j = &all;
  std::string base = f + ": ";
  if (!key_name.empty()) {
    j = &member(all, key_name.c_str(), f);
    base = f + ": " + key_name + ".";
  }
  if (!j->is_object() || j->empty())
    fail(key_name.empty() ? f : f + ": " + key_name, "expected an object mapping obj_id strings to keypoint lists");
  std::map<int, std::vector<Eigen::Vector3d>> out;
  for (auto it = j->begin(); it != j->end(); ++it) {
    const std::string where = base + it.key();
    if (key_name.empty() && it.value().is_object())
      fail(f, "key \"" + it.key() + "\" holds an object, not a keypoint list: name the dataset with --keypoints-key (e.g. " +
                  it.key() + ")");
    if (key_name.empty() && it.value().is_string()) continue;  // a "description" or "source" note
    const int id = id_key(it.key(), key_name.empty() ? f : f + ": " + key_name);
    array(it.value(), where);
    if (it.value().size() < 4) fail(where, "at least 4 keypoints are needed for a pose");
    std::vector<Eigen::Vector3d> pts;
    for (std::size_t n = 0; n < it.value().size(); ++n) {
      const std::vector<double> v = numbers(it.value()[n], item(where, n), 3);
      pts.emplace_back(v[0] / 1000.0, v[1] / 1000.0, v[2] / 1000.0);
    }
    out[id] = std::move(pts);
  }
  if (out.empty()) fail(key_name.empty() ? f : f + ": " + key_name, "no keypoint lists (obj_id -> [[x, y, z], ...] mm)");
  return out;
}

/// One annotated instance of scene_gt.json.
struct GtInstance {
  int obj_id = 0;
  cp::Pose<double> pose;
  double visib_fract = -1.0;
};

struct Image {
  cp::PinholeCamera<double> camera;
  std::vector<GtInstance> gt;
};

/// (scene_id, im_id) -> the image's camera and ground truth.
using Scenes = std::map<std::pair<int, int>, Image>;

inline void read_scene(const fs::path& dir, int scene_id, double rotation_tolerance, Scenes& scenes) {
  const fs::path cam_path = dir / "scene_camera.json", gt_path = dir / "scene_gt.json", info_path = dir / "scene_gt_info.json";
  const json cam = read_json(cam_path, "scene_camera.json");
  const json gt = read_json(gt_path, "scene_gt.json");
  const std::string fc = cam_path.string(), fg = gt_path.string();
  if (!cam.is_object()) fail(fc, "expected an object keyed by im_id");
  if (!gt.is_object()) fail(fg, "expected an object keyed by im_id");
  std::map<int, cp::PinholeCamera<double>> cameras;
  for (auto it = cam.begin(); it != cam.end(); ++it) {
    const std::string where = fc + ": \"" + it.key() + "\"";
    const int im = id_key(it.key(), fc);
    const std::vector<double> k = numbers(member(it.value(), "cam_K", where), key(where, "cam_K"), 9);
    Eigen::Matrix3d K;
    K << k[0], k[1], k[2], k[3], k[4], k[5], k[6], k[7], k[8];
    try {
      cameras.emplace(im, cp::PinholeCamera<double>(K));
    } catch (const cp::invalid_argument& e) {
      fail(key(where, "cam_K"), std::string("not a camera: ") + e.what());
    }
  }
  for (auto it = gt.begin(); it != gt.end(); ++it) {
    const std::string where = fg + ": \"" + it.key() + "\"";
    const int im = id_key(it.key(), fg);
    const auto c = cameras.find(im);
    if (c == cameras.end()) fail(where, "image " + it.key() + " has no cam_K in " + fc);
    Image image{c->second, {}};
    array(it.value(), where);
    for (std::size_t i = 0; i < it.value().size(); ++i) {
      const std::string wi = item(where, i);
      const json& g = it.value()[i];
      GtInstance inst;
      inst.obj_id = integer(member(g, "obj_id", wi), key(wi, "obj_id"));
      const std::vector<double> r = numbers(member(g, "cam_R_m2c", wi), key(wi, "cam_R_m2c"), 9);
      const std::vector<double> t = numbers(member(g, "cam_t_m2c", wi), key(wi, "cam_t_m2c"), 3);
      inst.pose.R << r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7], r[8];
      if (!cp::is_rotation(inst.pose.R, rotation_tolerance))
        fail(key(wi, "cam_R_m2c"), "not a rotation (orthonormality error " +
                                       std::to_string(cp::orthonormality_error(inst.pose.R)) + ", determinant " +
                                       std::to_string(inst.pose.R.determinant()) + ")");
      inst.pose.t = Eigen::Vector3d(t[0] / 1000.0, t[1] / 1000.0, t[2] / 1000.0);
      image.gt.push_back(inst);
    }
    scenes[{scene_id, im}] = std::move(image);
  }
  std::error_code ec;
  if (!fs::exists(info_path, ec)) return;
  const json info = read_json(info_path, "scene_gt_info.json");
  const std::string fi = info_path.string();
  if (!info.is_object()) fail(fi, "expected an object keyed by im_id");
  for (auto it = info.begin(); it != info.end(); ++it) {
    const std::string where = fi + ": \"" + it.key() + "\"";
    const auto s = scenes.find({scene_id, id_key(it.key(), fi)});
    if (s == scenes.end()) fail(where, "image " + it.key() + " is not in " + fg);
    array(it.value(), where, s->second.gt.size());
    for (std::size_t i = 0; i < it.value().size(); ++i) {
      const std::string wi = item(where, i);
      const auto v = it.value()[i].find("visib_fract");
      if (!it.value()[i].is_object()) fail(wi, "expected an object");
      if (v == it.value()[i].end()) continue;
      const double f = number(*v, key(wi, "visib_fract"));
      if (f < 0.0 || f > 1.0) fail(key(wi, "visib_fract"), "must lie in [0, 1]");
      s->second.gt[i].visib_fract = f;
    }
  }
}

/// One prediction line.
struct Prediction {
  int scene_id = 0, im_id = 0, obj_id = 0;
  std::optional<int> gt_index;
  cp::KeypointPrediction<double> gaussians;
  std::size_t line = 0;
};

inline std::vector<Prediction> predictions(const fs::path& path, const std::map<int, std::vector<Eigen::Vector3d>>& points,
                                           const std::string& keypoints_file) {
  const std::string text = read_text(path, "the predictions file");
  const std::string f = path.string();
  std::vector<Prediction> out;
  std::size_t begin = 0, line = 0;
  while (begin < text.size()) {
    const std::size_t end = text.find('\n', begin);
    const bool last = end == std::string::npos;
    std::string s = text.substr(begin, last ? std::string::npos : end - begin);
    begin = last ? text.size() : end + 1;
    ++line;
    if (!s.empty() && s.back() == '\r') s.pop_back();
    if (s.find_first_not_of(" \t") == std::string::npos) continue;  // blank lines are allowed
    const std::string where = f + ":" + std::to_string(line);
    json j;
    try {
      j = json::parse(s);
    } catch (const json::exception& e) {
      if (last) fail(where, "the last line is truncated or not valid JSON (" + std::string(e.what()) + ")");
      fail(where, "not valid JSON (" + std::string(e.what()) + ")");
    }
    Prediction p;
    p.line = line;
    p.scene_id = integer(member(j, "scene_id", where), key(where, "scene_id"));
    p.im_id = integer(member(j, "im_id", where), key(where, "im_id"));
    p.obj_id = integer(member(j, "obj_id", where), key(where, "obj_id"));
    if (const auto g = j.find("gt_index"); g != j.end()) p.gt_index = integer(*g, key(where, "gt_index"));
    const auto kp = points.find(p.obj_id);
    if (kp == points.end())
      fail(key(where, "obj_id"), "object " + std::to_string(p.obj_id) + " has no keypoints in " + keypoints_file);
    const std::size_t N = kp->second.size();
    const json& means = array(member(j, "keypoints_px", where), key(where, "keypoints_px"));
    const json& covs = array(member(j, "covariances_px2", where), key(where, "covariances_px2"));
    if (means.size() != N)
      fail(key(where, "keypoints_px"), std::to_string(means.size()) + " keypoints, but object " +
                                           std::to_string(p.obj_id) + " has " + std::to_string(N));
    if (covs.size() != N)
      fail(key(where, "covariances_px2"), std::to_string(covs.size()) + " covariances, but object " +
                                              std::to_string(p.obj_id) + " has " + std::to_string(N));
    p.gaussians.reserve(N);
    for (std::size_t n = 0; n < N; ++n) {
      const std::vector<double> m = numbers(means[n], item(key(where, "keypoints_px"), n), 2);
      const std::string wc = item(key(where, "covariances_px2"), n);
      array(covs[n], wc, 2);
      const std::vector<double> r0 = numbers(covs[n][0], item(wc, 0), 2), r1 = numbers(covs[n][1], item(wc, 1), 2);
      Eigen::Matrix2d S;
      S << r0[0], r0[1], r1[0], r1[1];
      if (S(0, 1) != S(1, 0)) fail(wc, "not symmetric");
      try {
        p.gaussians.emplace_back(Eigen::Vector2d(m[0], m[1]), S);
      } catch (const cp::invalid_argument& e) {
        fail(wc, e.what());
      }
    }
    out.push_back(std::move(p));
  }
  return out;
}

inline Eigen::Vector2d centroid(const std::vector<Eigen::Vector2d>& x) {
  Eigen::Vector2d c = Eigen::Vector2d::Zero();
  for (const auto& p : x) c += p;
  return c / double(x.size());
}

/// The instance's true keypoints, or an error naming the instance when one is behind the camera.
inline std::vector<Eigen::Vector2d> project(const cp::PinholeCamera<double>& camera, const cp::Pose<double>& pose,
                                            const std::vector<Eigen::Vector3d>& points, const std::string& what) {
  std::vector<Eigen::Vector2d> x;
  x.reserve(points.size());
  for (std::size_t n = 0; n < points.size(); ++n) {
    const Eigen::Vector3d p = pose.transform(points[n]);
    if (!cp::PinholeCamera<double>::in_front(p))
      fail(what, "keypoint " + std::to_string(n) + " is behind the camera at the annotated pose");
    x.push_back(camera(p));
  }
  return x;
}

}  // namespace impl

/// Reads a BOP dataset and the predictions; see the file comment.
/// @throws conformal_pose::invalid_argument naming the file and the line or key of the first error.
inline Dataset read_dataset(const ReadOptions& o) {
  if (o.calibration_scenes.empty() && !(o.calibration_fraction > 0.0 && o.calibration_fraction < 1.0))
    impl::fail("--calibration-fraction", "must lie in (0, 1)");
  std::error_code ec;
  if (!fs::is_directory(o.dataset, ec)) impl::fail(o.dataset.string(), "not a directory (the BOP dataset)");
  const fs::path split_dir = o.dataset / o.split;
  if (!fs::is_directory(split_dir, ec)) impl::fail(split_dir.string(), "no such split folder");

  Dataset d;
  const Eigen::Vector2i size = impl::image_size(o.dataset);
  const fs::path info_path = impl::models_info_path(o.dataset);
  const json models = impl::read_json(info_path, "models_info.json");
  if (!models.is_object()) impl::fail(info_path.string(), "expected an object keyed by obj_id");
  const auto points = impl::keypoints(o.keypoints, o.keypoints_key);

  std::vector<std::pair<int, fs::path>> scene_dirs;
  for (const auto& e : fs::directory_iterator(split_dir, ec)) {
    const std::string name = e.path().filename().string();
    if (e.is_directory() && name.size() == 6 && name.find_first_not_of("0123456789") == std::string::npos)
      scene_dirs.emplace_back(std::stoi(name), e.path());
  }
  if (scene_dirs.empty()) impl::fail(split_dir.string(), "no scene folders (NNNNNN)");
  std::sort(scene_dirs.begin(), scene_dirs.end());
  impl::Scenes scenes;
  for (const auto& [id, dir] : scene_dirs) impl::read_scene(dir, id, o.rotation_tolerance, scenes);
  d.scenes = scene_dirs.size();
  d.images = scenes.size();
  for (int s : o.calibration_scenes)
    if (std::none_of(scene_dirs.begin(), scene_dirs.end(), [&](const auto& p) { return p.first == s; }))
      impl::fail("--calibration-scenes", "scene " + std::to_string(s) + " is not in " + split_dir.string());

  const std::vector<impl::Prediction> preds = impl::predictions(o.predictions, points, o.keypoints.string());
  d.predictions = preds.size();

  // Duplicates: the same (scene, image, object, gt_index), or, without gt_index, more predictions of
  // an object in an image than it has instances there.
  std::map<std::tuple<int, int, int, int>, std::size_t> seen;  // gt_index -1: none given
  for (const auto& p : preds) {
    const auto k = std::make_tuple(p.scene_id, p.im_id, p.obj_id, p.gt_index ? *p.gt_index : -1);
    const std::string where = o.predictions.string() + ":" + std::to_string(p.line);
    if (p.gt_index && seen.count(k))
      impl::fail(where, "duplicate prediction: scene " + std::to_string(p.scene_id) + " image " +
                            std::to_string(p.im_id) + " obj " + std::to_string(p.obj_id) + " gt_index " +
                            std::to_string(*p.gt_index) + " already on line " + std::to_string(seen[k]));
    seen.emplace(k, p.line);
  }

  // Matching, per (scene, image, object).
  struct Match {
    int scene_id, im_id, gt_index;
    const impl::Prediction* prediction;
  };
  std::map<int, std::vector<Match>> matched;  // obj_id -> matches
  std::map<int, ObjectCounts> counts;
  std::map<std::tuple<int, int, int>, std::vector<const impl::Prediction*>> groups;
  for (const auto& p : preds) {
    groups[{p.scene_id, p.im_id, p.obj_id}].push_back(&p);
    counts[p.obj_id].obj_id = p.obj_id;
  }
  std::set<std::tuple<int, int, int>> taken;  // (scene, image, gt index)
  for (const auto& [k, group] : groups) {
    const auto [scene_id, im_id, obj_id] = k;
    const auto s = scenes.find({scene_id, im_id});
    std::vector<int> candidates;
    if (s != scenes.end())
      for (std::size_t i = 0; i < s->second.gt.size(); ++i)
        if (s->second.gt[i].obj_id == obj_id) candidates.push_back(int(i));
    std::vector<const impl::Prediction*> free;
    for (const impl::Prediction* p : group) {
      if (!p->gt_index) {
        free.push_back(p);
        continue;
      }
      const std::string where = o.predictions.string() + ":" + std::to_string(p->line) + ".gt_index";
      if (s == scenes.end())
        impl::fail(where, "scene " + std::to_string(scene_id) + " image " + std::to_string(im_id) + " is not in " +
                              split_dir.string());
      if (std::find(candidates.begin(), candidates.end(), *p->gt_index) == candidates.end())
        impl::fail(where, std::to_string(*p->gt_index) + " is not an instance of obj " + std::to_string(obj_id) +
                              " in scene " + std::to_string(scene_id) + " image " + std::to_string(im_id));
      matched[obj_id].push_back({scene_id, im_id, *p->gt_index, p});
      taken.insert({scene_id, im_id, *p->gt_index});
    }
    if (free.empty()) continue;
    std::vector<int> open;
    for (int c : candidates)
      if (!taken.count({scene_id, im_id, c})) open.push_back(c);
    if (free.size() > std::max<std::size_t>(1, open.size()))
      impl::fail(o.predictions.string() + ":" + std::to_string(free.back()->line),
                 "duplicate prediction: scene " + std::to_string(scene_id) + " image " + std::to_string(im_id) +
                     " obj " + std::to_string(obj_id) + " has " + std::to_string(open.size()) +
                     " unclaimed instance(s) and " + std::to_string(free.size()) +
                     " predictions without gt_index (the first on line " + std::to_string(free.front()->line) + ")");
    // Greedy nearest centres: all (prediction, instance) pairs by distance, each side used once.
    std::vector<std::tuple<double, std::size_t, int>> pairs;
    for (std::size_t a = 0; a < free.size(); ++a)
      for (int c : open) {
        const impl::GtInstance& g = s->second.gt[std::size_t(c)];
        std::vector<Eigen::Vector2d> means;
        for (const auto& kg : free[a]->gaussians) means.push_back(kg.mean());
        const std::string what = "scene " + std::to_string(scene_id) + " image " + std::to_string(im_id) + " obj " +
                                 std::to_string(obj_id) + " instance " + std::to_string(c);
        const double dist =
            (impl::centroid(means) - impl::centroid(impl::project(s->second.camera, g.pose, points.at(obj_id), what))).norm();
        pairs.emplace_back(dist, a, c);
      }
    std::sort(pairs.begin(), pairs.end());
    std::vector<bool> used(free.size(), false);
    for (const auto& [dist, a, c] : pairs) {
      if (used[a] || taken.count({scene_id, im_id, c})) continue;
      used[a] = true;
      taken.insert({scene_id, im_id, c});
      matched[obj_id].push_back({scene_id, im_id, c, free[a]});
    }
    for (bool u : used) counts[obj_id].predictions_without_gt += !u;
  }

  // Ground truth without a prediction, for the predicted objects; the others are not evaluated.
  for (const auto& [si, image] : scenes)
    for (std::size_t i = 0; i < image.gt.size(); ++i) {
      ++d.gt_instances;
      const int obj = image.gt[i].obj_id;
      if (!counts.count(obj)) {
        ++d.gt_of_unpredicted_objects;
        continue;
      }
      if (!taken.count({si.first, si.second, int(i)})) ++counts[obj].gt_without_prediction;
    }

  // One split per object: instances in (scene, image, gt index) order, then calibration and test.
  if (o.calibration_scenes.empty()) {
    std::ostringstream rule;
    rule << "per object, a seeded draw (seed " << o.seed << ") of " << o.calibration_fraction * 100.0
         << " % of the matched instances for calibration, the rest for test";
    d.split_rule = rule.str();
  } else {
    std::string list;
    for (int s : o.calibration_scenes) list += (list.empty() ? "" : ",") + std::to_string(s);
    d.split_rule = "scenes " + list + " for calibration, the other scenes for test";
  }
  for (auto& [obj_id, ms] : matched) {
    std::sort(ms.begin(), ms.end(), [](const Match& a, const Match& b) {
      return std::tie(a.scene_id, a.im_id, a.gt_index) < std::tie(b.scene_id, b.im_id, b.gt_index);
    });
    const json* info = nullptr;
    const std::string id = std::to_string(obj_id);
    if (const auto it = models.find(id); it != models.end()) info = &*it;
    if (!info) impl::fail(info_path.string(), "object " + id + " (predicted) has no entry");
    ev::EvaluationSplit sp;
    sp.name = id;
    sp.object_id = obj_id;
    sp.object_name = "obj_" + std::string(6 - std::min<std::size_t>(6, id.size()), '0') + id;
    sp.image_size = size;
    sp.symmetry = impl::symmetry_group(*info, info_path.string() + ": \"" + id + "\"", o.symmetry_options);
    sp.simulated = false;
    sp.source = "BOP dataset " + o.dataset.string() + ", split " + o.split + ", predictions " + o.predictions.string();
    sp.seed = o.seed;
    std::vector<ev::EvaluationInstance> all;
    for (const Match& m : ms) {
      const impl::Image& image = scenes.at({m.scene_id, m.im_id});
      const impl::GtInstance& g = image.gt[std::size_t(m.gt_index)];
      ev::EvaluationInstance im;
      im.object_id = obj_id;
      im.object_name = sp.object_name;
      im.pose_gt = g.pose;
      im.keypoints_3d = points.at(obj_id);
      im.keypoints_2d_gt = impl::project(image.camera, g.pose, im.keypoints_3d,
                                         "scene " + std::to_string(m.scene_id) + " image " + std::to_string(m.im_id) +
                                             " obj " + id + " instance " + std::to_string(m.gt_index));
      im.predictions = m.prediction->gaussians;
      im.camera = image.camera;
      im.scene_id = m.scene_id;
      im.im_id = m.im_id;
      im.gt_index = m.gt_index;
      im.visib_fract = g.visib_fract;
      all.push_back(std::move(im));
    }
    // The split's camera: the instances' own when they all share one, so one estimator serves all.
    sp.camera = *all.front().camera;
    bool shared = true;
    for (const auto& im : all) shared = shared && im.camera->K() == sp.camera.K();
    if (shared)
      for (auto& im : all) im.camera.reset();
    std::vector<bool> calibration(all.size(), false);
    if (!o.calibration_scenes.empty()) {
      for (std::size_t i = 0; i < all.size(); ++i)
        calibration[i] = std::find(o.calibration_scenes.begin(), o.calibration_scenes.end(), all[i].scene_id) !=
                         o.calibration_scenes.end();
    } else {
      // A seeded Fisher-Yates over the instance order; the first round(F n) calibrate.
      std::vector<std::size_t> order(all.size());
      for (std::size_t i = 0; i < order.size(); ++i) order[i] = i;
      ev::PortableRandom rng(ev::derive_seed(o.seed, 0x424F50ull, static_cast<std::uint64_t>(obj_id)));
      for (std::size_t i = order.size(); i > 1; --i) std::swap(order[i - 1], order[std::size_t(rng.index(i))]);
      const auto k = static_cast<std::size_t>(std::llround(o.calibration_fraction * double(all.size())));
      for (std::size_t i = 0; i < k; ++i) calibration[order[i]] = true;
    }
    for (std::size_t i = 0; i < all.size(); ++i) {
      auto& part = calibration[i] ? sp.calibration : sp.test;
      all[i].index = part.size();
      part.push_back(std::move(all[i]));
    }
    ObjectCounts& c = counts[obj_id];
    c.calibration = sp.calibration.size();
    c.test = sp.test.size();
    d.splits.push_back(std::move(sp));
  }
  // The splits' objects in their order, then those whose predictions all went unmatched (no split).
  for (const auto& sp : d.splits) d.objects.push_back(counts.at(sp.object_id));
  for (const auto& [obj_id, c] : counts)
    if (!matched.count(obj_id)) d.objects.push_back(c);
  return d;
}

}  // namespace bop
}  // namespace cp_eval
