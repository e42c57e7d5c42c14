// conformal-pose calibrate-pose: the PoseConformal scales c_R, c_t from ground-truth poses, plus the
// Joint scale (and its block weights) and the JointProduct scales from the same instances; with
// "symmetries", every score the min over the equivalents pose_gt * S.
#include <iostream>

#include "cli_pose.hpp"

namespace cp_cli {

std::string usage_calibrate_pose() {
  return "calibrate-pose [--epsilon E] [--quantile Q | --calibration FILE] [--score S] [--rotation R]\n         " +
         loss_usage();
}

int run_calibrate_pose(int argc, char** argv) {
  std::vector<std::string> allowed{"epsilon", "quantile", "calibration", "score", "rotation"};
  for (const std::string& o : loss_options()) allowed.push_back(o);
  const Args args(argc, argv, 1, allowed);
  const double eps = epsilon_option(args);
  const std::string rotation = rotation_option(args);
  std::string score = args.choice("score", "mahalanobis", score_names());
  const double q = quantile_option(args, score);
  if (!std::isfinite(q)) throw CliError("--calibration: the keypoint quantile is infinite; no pose scale can be calibrated");

  const json in = parse_json(read_stdin(), "stdin");
  const auto cam = camera(in);
  const auto points = object_points(in);
  const conformal_pose::SymmetryGroup symmetries = symmetry_group(in);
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
      conformal_pose::PinholePoseEstimator<Loss> est(
          conformal_pose::PinholeObjective<Loss>(cam, points, loss), conformal_pose::EpnpInitializer(cam, points));
      std::vector<conformal_pose::KeypointRegions<double>> regions;
      regions.reserve(preds.size());
      for (const auto& p : preds) regions.push_back(regions_from(p, q, score));
      return conformal_pose::calibrate_pose_scales<Param>(est, preds, regions, poses, eps,
                                                          conformal_pose::QuantileRule::Exact, symmetries);
    });
  });

  // Every entry from the library's one description of a pose calibration (pipeline/front_end.hpp),
  // +inf as null; then the chart and score it holds for.
  ojson out;
  const auto or_null = [](double v) { return std::isfinite(v) ? ojson(v) : ojson(nullptr); };
  for (const conformal_pose::CalibrationField& f : conformal_pose::pose_calibration_fields(cal)) {
    switch (f.kind) {
      case conformal_pose::FieldKind::Scale: out[f.key] = or_null(f.values[0]); break;
      case conformal_pose::FieldKind::Pair: out[f.key] = ojson::array({or_null(f.values[0]), or_null(f.values[1])}); break;
      case conformal_pose::FieldKind::Count: out[f.key] = static_cast<std::size_t>(f.values[0]); break;
      case conformal_pose::FieldKind::Flag: out[f.key] = f.values[0] != 0.0; break;
      case conformal_pose::FieldKind::Number: out[f.key] = f.values[0]; break;
    }
  }
  out["rotation"] = rotation;
  out["score"] = score;
  std::cout << out.dump(2) << std::endl;
  return 0;
}

}  // namespace cp_cli
