// Pose-side pieces shared by the region, calibrate-pose and sample subcommands: camera and object
// input, pose JSON, the quantile source, and dispatch over rotation charts and losses.
#pragma once

#include <string>
#include <vector>

#include "cli_common.hpp"
#include "conformal_pose/calibration/keypoint_calibrator.hpp"
#include "conformal_pose/camera/pinhole.hpp"
#include "conformal_pose/pipeline/deterministic_region.hpp"
#include "conformal_pose/pipeline/pose_calibration.hpp"
#include "conformal_pose/pipeline/pose_estimator.hpp"
#include "conformal_pose/rotation/euler_zyx.hpp"
#include "conformal_pose/rotation/parameterization.hpp"
#include "conformal_pose/rotation/symmetry.hpp"

namespace cp_cli {

inline conformal_pose::PinholeCamera<double> camera(const json& in) {
  const Eigen::Matrix3d K = mat<3, 3>(field(in, "camera_K", ""), "camera_K");
  return at_field("camera_K", [&] { return conformal_pose::PinholeCamera<double>(K); });
}

/// keypoints_3d_m, at least 4 points.
inline std::vector<Eigen::Vector3d> object_points(const json& in) {
  auto p = points3(field(in, "keypoints_3d_m", ""), "keypoints_3d_m");
  if (p.size() < 4) throw CliError("keypoints_3d_m: " + std::to_string(p.size()) + " points, at least 4 are needed");
  return p;
}

inline conformal_pose::Pose<double> pose(const json& j, const std::string& path) {
  conformal_pose::Pose<double> p;
  p.R = mat<3, 3>(field(j, "R", path), join(path, "R"));
  p.t = vec<3>(field(j, "t_m", path), join(path, "t_m"));
  if (!conformal_pose::is_rotation(p.R))
    throw CliError(join(path, "R") + ": not a rotation matrix (max |R^T R - I| = " +
                   std::to_string(conformal_pose::orthonormality_error(p.R)) + ", det " + std::to_string(p.R.determinant()) + ")");
  return p;
}

/// The optional "symmetries" of an input: {"discrete": [4x4 [R t; 0 0 0 1], t in m], "continuous":
/// [{"axis": [3], "offset_m": [3]}], "max_step": 0.01}, each key optional; absent: the identity alone.
inline conformal_pose::SymmetryGroup symmetry_group(const json& in) {
  if (!in.contains("symmetries")) return conformal_pose::SymmetryGroup();
  const json& s = in["symmetries"];
  if (!s.is_object()) throw CliError("symmetries: expected an object with discrete, continuous, max_step");
  for (auto it = s.begin(); it != s.end(); ++it)
    if (it.key() != "discrete" && it.key() != "continuous" && it.key() != "max_step")
      throw CliError("symmetries." + it.key() + ": unknown key (discrete, continuous, max_step)");
  std::vector<conformal_pose::Pose<double>> discrete;
  std::vector<conformal_pose::ContinuousSymmetry> continuous;
  conformal_pose::SymmetryOptions options;
  if (s.contains("discrete")) {
    const json& d = array(s["discrete"], "symmetries.discrete");
    for (std::size_t k = 0; k < d.size(); ++k) {
      const std::string path = index("symmetries.discrete", k);
      const Eigen::Matrix4d M = mat<4, 4>(d[k], path);
      discrete.push_back(at_field(path, [&] { return conformal_pose::symmetry_from_matrix(M, "transform"); }));
    }
  }
  if (s.contains("continuous")) {
    const json& c = array(s["continuous"], "symmetries.continuous");
    for (std::size_t k = 0; k < c.size(); ++k) {
      const std::string path = index("symmetries.continuous", k);
      continuous.push_back({vec<3>(field(c[k], "axis", path), join(path, "axis")),
                            vec<3>(field(c[k], "offset_m", path), join(path, "offset_m"))});
    }
  }
  if (s.contains("max_step")) options.max_step = number(s["max_step"], "symmetries.max_step");
  return at_field("symmetries", [&] { return conformal_pose::SymmetryGroup(discrete, continuous, options); });
}

inline ojson pose_json(const conformal_pose::Pose<double>& p) {
  ojson o;
  o["R"] = to_json(p.R);
  o["t_m"] = to_json(p.t);
  o["euler_zyx_deg"] = to_json(conformal_pose::matrix_to_euler_zyx(p.R));
  return o;
}

/// The keypoint quantile: --quantile Q, or --calibration FILE (the output of `calibrate`).
/// Returns +inf for a calibration file whose quantile is infinite. Sets `score` from the file when
/// --score was not given; a conflicting --score is an error.
inline double quantile_option(const Args& a, std::string& score) {
  if (a.has("quantile") && a.has("calibration")) throw CliError("--quantile and --calibration: give one, not both");
  if (a.has("quantile")) {
    const double q = a.number("quantile", 0.0);
    if (!(q > 0.0)) throw CliError("--quantile: must be positive, got " + a.get("quantile", ""));
    return q;
  }
  if (!a.has("calibration")) throw CliError("--quantile or --calibration: one is needed with predictions input");
  const std::string file = a.get("calibration", "");
  const json c = parse_json(read_file(file, "--calibration"), "--calibration " + file);
  const json& s = field(c, "score", "");
  if (!s.is_string()) throw CliError("--calibration " + file + ": score: expected a string");
  if (a.has("score") && a.get("score", "") != s.get<std::string>())
    throw CliError("--score " + a.get("score", "") + " does not match the calibration file's score " + s.get<std::string>());
  score = s.get<std::string>();
  const json& q = field(c, "quantile", "");
  if (q.is_null()) return std::numeric_limits<double>::infinity();
  const double v = number(q, "--calibration " + file + ": quantile");
  if (!(v > 0.0)) throw CliError("--calibration " + file + ": quantile must be positive");
  return v;
}

/// The --rotation values: the built-in charts' own names.
inline std::vector<std::string> rotation_names() { return conformal_pose::type_name_list<conformal_pose::BuiltinCharts>(); }

/// --rotation (default tangent), checked against rotation_names().
inline std::string rotation_option(const Args& a) { return a.choice("rotation", conformal_pose::Tangent::name, rotation_names()); }

/// Calls f(ParamTag{}) for a name from rotation_names().
template <class F>
auto with_rotation(const std::string& name, F&& f) {
  return conformal_pose::with_chart(name, "--rotation", f);
}

/// The options of the loss: --loss and one per loss parameter (--huber-delta, --cauchy-scale).
inline std::vector<std::string> loss_options() {
  std::vector<std::string> o{"loss"};
  for (const auto& p : conformal_pose::loss_parameter_specs("-")) o.push_back(p.key);
  return o;
}

/// The loss options of a synopsis: "[--loss huber|quadratic|cauchy] [--huber-delta DELTA] ...".
inline std::string loss_usage() {
  std::string out = "[--loss " + conformal_pose::type_choices<conformal_pose::BuiltinLosses>() + "]";
  for (const auto& p : conformal_pose::loss_parameter_specs("-")) {
    std::string upper = p.parameter;
    for (char& c : upper) c = static_cast<char>(c - 'a' + 'A');
    out += " [--" + p.key + " " + upper + "]";
  }
  return out;
}

/// Calls f(loss) for --loss (default huber) and its parameter option; a parameter option of another
/// loss is an error.
template <class F>
auto with_loss(const Args& a, F&& f) {
  const std::string loss = a.get("loss", conformal_pose::type_name_list<conformal_pose::BuiltinLosses>().front());
  const auto given = [&](const std::string& key) -> std::optional<double> {
    const std::string name = key.substr(2);  // without "--"
    return a.has(name) ? std::optional<double>(a.number(name, 0.0)) : std::nullopt;
  };
  const std::optional<double> parameter = conformal_pose::loss_parameter(loss, "--", "-", given);
  return conformal_pose::with_loss(loss, "--loss", parameter, "--", "-", [&](auto l) { return f(l); });
}

/// Keypoint regions from `predictions` and the quantile under `score`.
inline conformal_pose::KeypointRegions<double> regions_from(const conformal_pose::KeypointPrediction<double>& p, double q,
                                                            const std::string& score) {
  return with_score(score, [&](auto tag) { return conformal_pose::KeypointCalibrator<decltype(tag)>::regions(p, q); });
}

/// keypoint_balls: [{"center_px":[u,v],"radius_px":r},..]
inline conformal_pose::KeypointRegions<double> balls(const json& j, const std::string& path) {
  array(j, path);
  if (j.empty()) throw CliError(path + ": empty");
  conformal_pose::KeypointRegions<double> out;
  for (std::size_t i = 0; i < j.size(); ++i) {
    const std::string p = index(path, i);
    const Eigen::Vector2d c = vec<2>(field(j[i], "center_px", p), join(p, "center_px"));
    const double r = number(field(j[i], "radius_px", p), join(p, "radius_px"));
    out.push_back(at_field(join(p, "radius_px"), [&] { return conformal_pose::KeypointRegion<double>::ball(c, r); }));
  }
  return out;
}

/// A failed pipeline is an error for the tool (exit 2 with the reason).
template <class Result>
void require_ok(const Result& r, const std::string& what) {
  if (!r.ok()) throw CliError(what + ": " + r.message);
}

}  // namespace cp_cli
