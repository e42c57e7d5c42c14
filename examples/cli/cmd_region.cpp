// conformal-pose region: keypoint regions -> pose, IFT Jacobian, pose covariance and ellipsoids.
#include <iostream>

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

/// A positive scale from the calibration file; null = +inf (calibration set too small for eps).
double scale_from(const json& j, const std::string& what, const std::string& file) {
  const double v = j.is_null() ? std::numeric_limits<double>::infinity() : number(j, what);
  if (!(v > 0.0)) throw CliError("--pose-calibration " + file + ": " + what + " must be positive");
  return v;
}

/// The scales `rule` needs from the calibrate-pose file (a file of another chart is refused).
void pose_scales_from(const Args& a, const std::string& rotation, const std::string& rule_name,
                      conformal_pose::PoseRegionOptions& o) {
  if (!a.has("pose-calibration")) throw CliError("--region " + rule_name + " needs --pose-calibration FILE");
  const std::string file = a.get("pose-calibration", "");
  const json c = parse_json(read_file(file, "--pose-calibration"), "--pose-calibration " + file);
  if (c.contains("rotation") && c["rotation"] != rotation)
    throw CliError("--pose-calibration " + file + ": calibrated for --rotation " + c["rotation"].dump() +
                   ", not " + rotation);
  const auto missing = [&](const char* key) {
    if (!c.contains(key))
      throw CliError("--pose-calibration " + file + ": " + key + ": missing (re-run calibrate-pose for --region " +
                     rule_name + ")");
  };
  if (o.rule == conformal_pose::RegionRule::PoseConformal) {
    o.scales.rotation = scale_from(field(c, "rotation_scale", ""), "rotation_scale", file);
    o.scales.translation = scale_from(field(c, "translation_scale", ""), "translation_scale", file);
  } else if (o.rule == conformal_pose::RegionRule::Joint) {
    missing("joint_scale");
    o.joint_scale.scale = scale_from(c["joint_scale"], "joint_scale", file);
    if (c.contains("joint_block_weights")) {
      const json& w = c["joint_block_weights"];
      if (!w.is_array() || w.size() != 2) throw CliError("--pose-calibration " + file + ": joint_block_weights: expected [w_R, w_t]");
      o.joint_scale.rotation_weight = number(w[0], "joint_block_weights[0]");
      o.joint_scale.translation_weight = number(w[1], "joint_block_weights[1]");
      if (!(o.joint_scale.rotation_weight > 0.0) || !(o.joint_scale.translation_weight > 0.0) ||
          !std::isfinite(o.joint_scale.rotation_weight) || !std::isfinite(o.joint_scale.translation_weight))
        throw CliError("--pose-calibration " + file + ": joint_block_weights must be positive and finite");
    }
  } else {
    missing("joint_product_scales");
    const json& p = c["joint_product_scales"];
    if (!p.is_array() || p.size() != 2) throw CliError("--pose-calibration " + file + ": joint_product_scales: expected [c_R, c_t]");
    o.joint_product_scales.rotation = scale_from(p[0], "joint_product_scales[0]", file);
    o.joint_product_scales.translation = scale_from(p[1], "joint_product_scales[1]", file);
  }
}
}  // namespace

int run_region(int argc, char** argv) {
  const Args args(argc, argv, 1,
                  {"quantile", "calibration", "score", "rotation", "region", "loss", "huber-delta", "pose-calibration"});
  const std::string rotation = rotation_option(args);
  const std::string rule_name =
      args.choice("region", "unit", {"unit", "linearized", "pose-conformal", "joint", "joint-product"});
  std::string score = args.choice("score", "mahalanobis", score_names());

  conformal_pose::PoseRegionOptions region_options;
  region_options.rule = rule_name == "unit"             ? conformal_pose::RegionRule::Unit
                        : rule_name == "linearized"     ? conformal_pose::RegionRule::Linearized
                        : rule_name == "pose-conformal" ? conformal_pose::RegionRule::PoseConformal
                        : rule_name == "joint"          ? conformal_pose::RegionRule::Joint
                                                        : conformal_pose::RegionRule::JointProduct;
  const bool calibrated_rule = rule_name == "pose-conformal" || rule_name == "joint" || rule_name == "joint-product";
  if (calibrated_rule) pose_scales_from(args, rotation, rule_name, region_options);
  else if (args.has("pose-calibration"))
    throw CliError("--pose-calibration: only with --region pose-conformal, joint or joint-product");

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
