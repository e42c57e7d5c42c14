// conformal-pose calibrate-pose: the PoseConformal scales c_R, c_t from ground-truth poses, plus the
// Joint scale (and its block weights) and the JointProduct scales from the same instances.
#include <iostream>

#include "cli_pose.hpp"

namespace cp_cli {

int run_calibrate_pose(int argc, char** argv) {
  const Args args(argc, argv, 1, {"epsilon", "quantile", "calibration", "score", "rotation", "loss", "huber-delta"});
  const double eps = epsilon_option(args);
  const std::string rotation = rotation_option(args);
  std::string score = args.choice("score", "mahalanobis", score_names());
  const double q = quantile_option(args, score);
  if (!std::isfinite(q)) throw CliError("--calibration: the keypoint quantile is infinite; no pose scale can be calibrated");

  const json in = parse_json(read_stdin(), "stdin");
  const auto cam = camera(in);
  const auto points = object_points(in);
  const json& instances = array(field(in, "instances", ""), "instances");
  if (instances.empty()) throw CliError("instances: empty calibration set");

  std::vector<conformal_pose::KeypointPrediction<double>> preds;
  std::vector<conformal_pose::Pose<double>> poses;
  for (std::size_t i = 0; i < instances.size(); ++i) {
    const std::string path = index("instances", i);
    preds.push_back(predictions(field(instances[i], "predictions", path), join(path, "predictions")));
    if (preds.back().size() != points.size())
      throw CliError(join(path, "predictions") + ": " + std::to_string(preds.back().size()) +
                     " keypoints but keypoints_3d_m has " + std::to_string(points.size()));
    poses.push_back(pose(field(instances[i], "pose_gt", path), join(path, "pose_gt")));
  }

  const auto cal = with_rotation(rotation, [&](auto param) {
    using Param = decltype(param);
    return with_loss(args, [&](auto loss) {
      using Loss = decltype(loss);
      conformal_pose::PoseEstimator<conformal_pose::PinholeObjective<Loss>, conformal_pose::EpnpInitializer> est(
          conformal_pose::PinholeObjective<Loss>(cam, points, loss), conformal_pose::EpnpInitializer(cam, points));
      std::vector<conformal_pose::KeypointRegions<double>> regions;
      regions.reserve(preds.size());
      for (const auto& p : preds) regions.push_back(regions_from(p, q, score));
      return conformal_pose::calibrate_pose_scales<Param>(est, preds, regions, poses, eps);
    });
  });

  ojson out;
  out["epsilon"] = eps;
  out["n"] = cal.n;
  out["rotation_scale"] = cal.rotation.finite ? ojson(cal.scales.rotation) : ojson(nullptr);
  out["translation_scale"] = cal.translation.finite ? ojson(cal.scales.translation) : ojson(nullptr);
  out["finite"] = cal.finite;
  // Joint rule (design.md 9): c, and the block weights fitted on the first half of the instances.
  out["joint_scale"] = cal.joint.finite ? ojson(cal.joint.scale.scale) : ojson(nullptr);
  out["joint_block_weights"] = ojson::array({cal.joint.scale.rotation_weight, cal.joint.scale.translation_weight});
  const auto or_null = [](double v) { return std::isfinite(v) ? ojson(v) : ojson(nullptr); };
  out["joint_product_scales"] =
      ojson::array({or_null(cal.joint_product.scales.rotation), or_null(cal.joint_product.scales.translation)});
  out["rotation"] = rotation;
  out["score"] = score;
  out["failed_instances"] = cal.invalid;
  std::cout << out.dump(2) << std::endl;
  return 0;
}

}  // namespace cp_cli
