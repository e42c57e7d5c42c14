// conformal-pose calibrate-pose: the PoseConformal scales c_R, c_t from ground-truth poses.
#include <iostream>

#include "cli_pose.hpp"

namespace cp_cli {

int run_calibrate_pose(int argc, char** argv) {
  const Args args(argc, argv, 1, {"epsilon", "quantile", "calibration", "score", "rotation", "loss", "huber-delta"});
  const double eps = epsilon_option(args);
  const std::string rotation = args.choice("rotation", "tangent", {"euler-zyx", "tangent", "axis-angle"});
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
      typename conformal_pose::DeterministicPoseRegion<Param, Loss>::Options opt;
      opt.loss = loss;
      conformal_pose::DeterministicPoseRegion<Param, Loss> est(cam, points, opt);
      std::vector<conformal_pose::PoseCalibrationRecord> records;
      for (std::size_t i = 0; i < preds.size(); ++i) {
        const auto regions = regions_from(preds[i], q, score);
        const auto& r = est.estimate(preds[i], regions);
        // A failed instance scores +inf: conservative, and keeps the ranks exchangeable.
        records.push_back(r.ok() ? conformal_pose::make_pose_calibration_record(r.region, poses[i])
                                 : conformal_pose::PoseCalibrationRecord{});
      }
      return conformal_pose::calibrate_pose_scales(records, eps);
    });
  });

  ojson out;
  out["epsilon"] = eps;
  out["n"] = cal.n;
  out["rotation_scale"] = cal.rotation.finite ? ojson(cal.scales.rotation) : ojson(nullptr);
  out["translation_scale"] = cal.translation.finite ? ojson(cal.scales.translation) : ojson(nullptr);
  out["finite"] = cal.finite;
  out["rotation"] = rotation;
  out["score"] = score;
  out["failed_instances"] = cal.invalid;
  std::cout << out.dump(2) << std::endl;
  return 0;
}

}  // namespace cp_cli
