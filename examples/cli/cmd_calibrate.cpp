// conformal-pose calibrate: instance scores of a calibration set -> conformal quantile (for a
// symmetric object, each the min over the keypoints of its equivalents).
#include <iostream>

#include "cli_common.hpp"
#include "conformal_pose/calibration/keypoint_calibrator.hpp"

namespace cp_cli {

std::string usage_calibrate() {
  return "calibrate [--epsilon E] [--score " + conformal_pose::type_choices<conformal_pose::BuiltinScores>() + "] [--rule " +
         conformal_pose::enum_choices<conformal_pose::QuantileRule>() + "]";
}

int run_calibrate(int argc, char** argv) {
  const Args args(argc, argv, 1, {"epsilon", "score", "rule"});
  const double eps = epsilon_option(args);
  const std::string score = args.choice("score", "mahalanobis", score_names());
  const conformal_pose::QuantileRule rule = rule_option(args);

  const json in = parse_json(read_stdin(), "stdin");
  const json& instances = array(field(in, "instances", ""), "instances");
  if (instances.empty()) throw CliError("instances: empty calibration set");

  std::vector<conformal_pose::CalibrationInstance<double>> cal;
  cal.reserve(instances.size());
  std::size_t N = 0;
  for (std::size_t i = 0; i < instances.size(); ++i) {
    const std::string path = index("instances", i);
    conformal_pose::CalibrationInstance<double> inst;
    inst.predictions = predictions(field(instances[i], "predictions", path), join(path, "predictions"));
    inst.keypoints_gt = points2(field(instances[i], "keypoints_2d_gt", path), join(path, "keypoints_2d_gt"));
    if (inst.keypoints_gt.size() != inst.predictions.size())
      throw CliError(join(path, "keypoints_2d_gt") + ": " + std::to_string(inst.keypoints_gt.size()) +
                     " keypoints but " + std::to_string(inst.predictions.size()) + " predictions");
    // A symmetric object: the keypoints of the other equivalent poses; the score is the min over all.
    if (instances[i].contains("keypoints_2d_gt_equivalents")) {
      const std::string eq_path = join(path, "keypoints_2d_gt_equivalents");
      const json& eq = array(instances[i]["keypoints_2d_gt_equivalents"], eq_path);
      for (std::size_t e = 0; e < eq.size(); ++e) {
        inst.keypoints_gt_equivalents.push_back(points2(eq[e], index(eq_path, e)));
        if (inst.keypoints_gt_equivalents.back().size() != inst.predictions.size())
          throw CliError(index(eq_path, e) + ": " + std::to_string(inst.keypoints_gt_equivalents.back().size()) +
                         " keypoints but " + std::to_string(inst.predictions.size()) + " predictions");
      }
    }
    if (i == 0) N = inst.predictions.size();
    if (inst.predictions.size() != N)
      throw CliError(join(path, "predictions") + ": " + std::to_string(inst.predictions.size()) +
                     " keypoints, instances[0] has " + std::to_string(N));
    cal.push_back(std::move(inst));
  }

  const auto q = with_score(score, [&](auto tag) {
    return conformal_pose::KeypointCalibrator<decltype(tag)>(eps, rule).calibrate(cal);
  });

  ojson out;
  out["epsilon"] = eps;
  out["score"] = score;
  out["rule"] = conformal_pose::to_string(rule);
  out["n"] = q.n;
  out["rank"] = q.rank;
  out["quantile"] = q.finite ? ojson(q.quantile) : ojson(nullptr);
  out["finite"] = q.finite;
  std::cout << out.dump(2) << std::endl;
  return 0;
}

}  // namespace cp_cli
