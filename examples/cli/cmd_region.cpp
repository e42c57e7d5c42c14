// conformal-pose region: keypoint regions -> pose, IFT Jacobian, pose covariance and ellipsoids.
#include <iostream>
#include <limits>
#include <optional>
#include <string>
#include <vector>

#include "cli_pose.hpp"

namespace cp_cli {

namespace {
ojson ellipsoid_json(const conformal_pose::Ellipsoid3& e, const char* volume_key) {
  ojson o;
  o["center"] = to_json(e.center);
  o["shape"] = to_json(e.shape);
  o["scale"] = e.bounded() ? ojson(e.scale) : ojson(nullptr);
  o[volume_key] = e.bounded() ? ojson(finite_out(e.volume(), volume_key)) : ojson(nullptr);
  return o;
}

ojson joint_json(const conformal_pose::Ellipsoid6& e) {
  ojson o;
  o["center"] = to_json(e.center);
  o["shape"] = to_json(e.shape);
  o["scale"] = e.bounded() ? ojson(e.scale) : ojson(nullptr);
  o["volume_deg3_m3"] = e.bounded() ? ojson(finite_out(e.volume(), "volume_deg3_m3")) : ojson(nullptr);
  return o;
}

/// The options of rule `rule`, with the scales a calibrated rule reads from the calibrate-pose file
/// (one of another chart is refused): the library's region_options on the file's keys.
conformal_pose::PoseRegionOptions region_options_from(const Args& a, const std::string& rotation, conformal_pose::RegionRule rule) {
  const std::string rule_name = conformal_pose::to_string(rule);
  if (!conformal_pose::is_calibrated(rule)) {
    if (a.has("pose-calibration")) throw CliError("--pose-calibration: only with --region " + conformal_pose::join_names(conformal_pose::calibrated_rule_names()));
    return conformal_pose::region_options(rule, {});
  }
  if (!a.has("pose-calibration")) throw CliError("--region " + rule_name + " needs --pose-calibration FILE");
  const std::string file = a.get("pose-calibration", "");
  const json c = parse_json(read_file(file, "--pose-calibration"), "--pose-calibration " + file);
  if (!c.is_object()) throw CliError("--pose-calibration " + file + ": expected a JSON object");
  const auto lookup = [&](const char* key) -> std::optional<std::vector<double>> {
    if (!c.contains(key)) return std::nullopt;
    const json& v = c[key];
    const auto value = [](const json& x, const std::string& what) {
      return x.is_null() ? std::numeric_limits<double>::infinity() : number(x, what);
    };
    if (!v.is_array()) return std::vector<double>{value(v, key)};
    std::vector<double> out;
    for (std::size_t i = 0; i < v.size(); ++i) out.push_back(value(v[i], index(key, i)));
    return out;
  };
  try {
    const json& chart = c.contains("rotation") ? c["rotation"] : json("");
    if (!chart.is_string()) throw CliError("rotation: expected a string");
    conformal_pose::check_calibration_chart(chart.get<std::string>(), rotation);
    return conformal_pose::region_options(rule, lookup);
  } catch (const conformal_pose::invalid_argument& e) {
    throw CliError("--pose-calibration " + file + ": " + e.what());
  } catch (const CliError& e) {
    throw CliError("--pose-calibration " + file + ": " + e.what());
  }
}
}  // namespace

std::string usage_region() {
  return "region [--quantile Q | --calibration FILE] [--score S] [--rotation " +
         conformal_pose::type_choices<conformal_pose::BuiltinCharts>() + "]\n         [--region " +
         conformal_pose::enum_choices<conformal_pose::RegionRule>() + "] [--pose-calibration FILE]\n         " + loss_usage();
}

int run_region(int argc, char** argv) {
  std::vector<std::string> allowed{"quantile", "calibration", "score", "rotation", "region", "pose-calibration"};
  for (const std::string& o : loss_options()) allowed.push_back(o);
  const Args args(argc, argv, 1, allowed);
  const std::string rotation = rotation_option(args);
  const conformal_pose::RegionRule rule =
      conformal_pose::from_string<conformal_pose::RegionRule>(args.get("region", "unit"), "--region");
  std::string score = args.choice("score", "mahalanobis", score_names());
  const conformal_pose::PoseRegionOptions region_options = region_options_from(args, rotation, rule);

  const json in = parse_json(read_stdin(), "stdin");
  const auto cam = camera(in);
  const auto points = object_points(in);
  const bool has_pred = in.contains("predictions"), has_balls = in.contains("keypoint_balls");
  if (has_pred == has_balls) throw CliError("predictions / keypoint_balls: give exactly one of them");

  conformal_pose::KeypointPrediction<double> preds;
  conformal_pose::KeypointRegions<double> regions;
  if (has_pred) {
    preds = predictions(in["predictions"], "predictions");
    if (preds.size() != points.size())
      throw CliError("predictions: " + std::to_string(preds.size()) + " keypoints but keypoints_3d_m has " +
                     std::to_string(points.size()));
    const double q = quantile_option(args, score);
    regions = regions_from(preds, q, score);
  } else {
    if (args.has("quantile") || args.has("calibration"))
      throw CliError("--quantile/--calibration: keypoint_balls are already calibrated");
    regions = balls(in["keypoint_balls"], "keypoint_balls");
    if (regions.size() != points.size())
      throw CliError("keypoint_balls: " + std::to_string(regions.size()) + " balls but keypoints_3d_m has " +
                     std::to_string(points.size()));
  }

  ojson out = with_rotation(rotation, [&](auto param) {
    using Param = decltype(param);
    return with_loss(args, [&](auto loss) {
      using Loss = decltype(loss);
      typename conformal_pose::DeterministicPoseRegion<Param, Loss>::Options opt;
      opt.loss = loss;
      opt.region = region_options;
      conformal_pose::DeterministicPoseRegion<Param, Loss> est(cam, points, opt);
      const auto& r = has_pred ? est.estimate(preds, regions) : est.estimate(regions);
      require_ok(r, "pose region");
      const auto J = conformal_pose::to_parameterization<Param>(r.ift.J_pose_keypoints, r.region.pose.R);
      ojson o;
      o["pose"] = pose_json(r.region.pose);
      o["gradient_norm"] = r.refine.gradient_norm;
      o["jacobian"] = to_json(J);
      o["pose_covariance"] = to_json(r.region.covariance);
      o["rotation_region"] = ellipsoid_json(r.region.rotation, "volume_deg3");
      o["translation_region"] = ellipsoid_json(r.region.translation, "volume_m3");
      // Joint: the blocks above are the 6-D region's shadows (block shape, scale c w_b).
      if (region_options.rule == conformal_pose::RegionRule::Joint) o["joint_region"] = joint_json(r.region.joint);
      if (r.region.near_singularity)
        o["warnings"] = ojson::array({std::string(Param::name) + " region reaches within " +
                                      std::to_string(region_options.singularity_warning_deg) +
                                      " deg of the chart's singularity (its centre is " +
                                      std::to_string(r.region.singularity_margin_deg) +
                                      " deg away): its volume is not meaningful; use --rotation tangent"});
      if (!conformal_pose::all_finite(J) || !conformal_pose::all_finite(r.region.covariance))
        throw CliError("pose region: result is not finite");
      return o;
    });
  });
  std::cout << out.dump(2) << std::endl;
  return 0;
}

}  // namespace cp_cli
