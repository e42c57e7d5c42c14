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

conformal_pose::PoseScales pose_scales_from(const Args& a, const std::string& rotation) {
  if (!a.has("pose-calibration")) throw CliError("--region pose-conformal needs --pose-calibration FILE");
  const std::string file = a.get("pose-calibration", "");
  const json c = parse_json(read_file(file, "--pose-calibration"), "--pose-calibration " + file);
  if (c.contains("rotation") && c["rotation"] != rotation)
    throw CliError("--pose-calibration " + file + ": calibrated for --rotation " + c["rotation"].dump() +
                   ", not " + rotation);
  conformal_pose::PoseScales s;
  const json& r = field(c, "rotation_scale", "");
  const json& t = field(c, "translation_scale", "");
  s.rotation = r.is_null() ? std::numeric_limits<double>::infinity() : number(r, "rotation_scale");
  s.translation = t.is_null() ? std::numeric_limits<double>::infinity() : number(t, "translation_scale");
  if (!(s.rotation > 0.0) || !(s.translation > 0.0)) throw CliError("--pose-calibration " + file + ": scales must be positive");
  return s;
}
}  // namespace

int run_region(int argc, char** argv) {
  const Args args(argc, argv, 1,
                  {"quantile", "calibration", "score", "rotation", "region", "loss", "huber-delta", "pose-calibration"});
  const std::string rotation = args.choice("rotation", "tangent", {"euler-zyx", "tangent", "axis-angle"});
  const std::string rule_name = args.choice("region", "unit", {"unit", "linearized", "pose-conformal"});
  std::string score = args.choice("score", "mahalanobis", score_names());

  conformal_pose::PoseRegionOptions region_options;
  region_options.rule = rule_name == "unit"         ? conformal_pose::RegionRule::Unit
                        : rule_name == "linearized" ? conformal_pose::RegionRule::Linearized
                                                    : conformal_pose::RegionRule::PoseConformal;
  if (region_options.rule == conformal_pose::RegionRule::PoseConformal) region_options.scales = pose_scales_from(args, rotation);
  else if (args.has("pose-calibration")) throw CliError("--pose-calibration: only with --region pose-conformal");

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
      if (r.region.near_singularity)
        o["warnings"] = ojson::array({std::string(Param::name) + " region reaches within " +
                                      std::to_string(region_options.singularity_warning_deg) +
                                      " deg of the chart's singularity (its centre is " +
                                      std::to_string(r.region.singularity_margin_deg) +
                                      " deg away): its volume is not meaningful; use --rotation tangent"});
      if (!conformal_pose::detail::all_finite(J) || !conformal_pose::detail::all_finite(r.region.covariance))
        throw CliError("pose region: result is not finite");
      return o;
    });
  });
  std::cout << out.dump(2) << std::endl;
  return 0;
}

}  // namespace cp_cli
