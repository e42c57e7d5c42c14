// A downstream user's program: calibrate a quantile, calibrate pose scales on simulated instances,
// then a region in two charts from the installed headers. It prints every number it computes in
// hexadecimal: run_consumer.cmake builds it header-only and against conformal_pose::compiled and
// requires the two outputs to be the same text, bit for bit.
#include <cmath>
#include <cstdio>
#include <vector>

#include <conformal_pose/conformal_pose.hpp>

namespace {

template <class M>
void print(const char* what, const M& m) {
  std::printf("%s", what);
  for (Eigen::Index i = 0; i < m.size(); ++i) std::printf(" %a", m.data()[i]);
  std::printf("\n");
}

}  // namespace

int main() {
  using namespace conformal_pose;
  const auto q = conformal_quantile(std::vector<double>{0.5, 1.5, 1.0, 2.0, 3.0, 2.5, 0.1, 0.7, 1.1}, 0.2);
  const auto ball = score_region<MahalanobisScore>(KeypointGaussian<double>(Eigen::Vector2d(1, 2), Eigen::Matrix2d::Identity()), q.quantile);
  std::printf("rank %zu quantile %a contains centre %d\n", q.rank, q.quantile, int(ball.contains(Eigen::Vector2d(1, 2))));
  if (q.rank != 8 || q.quantile != 2.5 || !ball.contains(Eigen::Vector2d(1, 2))) return 1;

  // Nine model points seen from 0.8 m, with deterministic pixel noise per instance.
  const PinholeCamera<double> camera(572.4, 573.6, 325.3, 242.0);
  std::vector<Eigen::Vector3d> points;
  for (int n = 0; n < 9; ++n) points.emplace_back(0.03 * (n % 3 - 1), 0.03 * (n / 3 - 1), 0.01 * (n % 2));
  const auto instance = [&](int k, Pose<double>& truth, KeypointPrediction<double>& predictions,
                            KeypointRegions<double>& regions) {
    truth.R = so3_exp(Eigen::Vector3d(0.1 * std::sin(k), 0.2 * std::cos(k), 0.05 * k));
    truth.t = Eigen::Vector3d(0.01 * k, -0.02, 0.8);
    predictions.clear();
    regions.clear();
    for (int n = 0; n < 9; ++n) {
      const Eigen::Vector2d noise(1.5 * std::sin(7 * k + n), 1.5 * std::cos(3 * k + 2 * n));
      const Eigen::Vector2d x = camera(Eigen::Vector3d(truth.R * points[n] + truth.t)) + noise;
      predictions.emplace_back(x, Eigen::Matrix2d::Identity() * 4.0);
      regions.push_back(KeypointRegion<double>::ball(x, 6.0));
    }
  };
  DeterministicPoseRegion<> pipeline(camera, points);
  std::vector<KeypointPrediction<double>> cal_predictions(20);
  std::vector<KeypointRegions<double>> cal_regions(20);
  std::vector<Pose<double>> cal_truth(20);
  for (int k = 0; k < 20; ++k) instance(k, cal_truth[k], cal_predictions[k], cal_regions[k]);
  const PoseScaleCalibration cal =
      calibrate_pose_scales<Tangent>(pipeline.estimator(), cal_predictions, cal_regions, cal_truth, 0.2);
  std::printf("scales %a %a joint %a\n", cal.scales.rotation, cal.scales.translation, cal.joint.parameters.scale);
  if (!cal.finite) return 1;

  Pose<double> truth;
  KeypointPrediction<double> predictions;
  KeypointRegions<double> regions;
  instance(42, truth, predictions, regions);
  PoseRegionOptions options;
  options.rule = RegionRule::PoseConformal;
  options.scales = cal.scales;
  pipeline.set_region_options(options);
  const auto& r = pipeline.estimate(predictions, regions);
  std::printf("status %s\n", to_string(r.status));
  if (!r.ok()) return 1;
  print("R", r.pose().R);
  print("t", r.pose().t);
  print("J", r.J_pose_keypoints());
  print("tangent rotation", r.region.rotation.shape);
  print("tangent translation", r.region.translation.shape);
  const PoseRegion<EulerZYX> euler = make_pose_region<EulerZYX>(r, regions, options);
  print("euler rotation", euler.rotation.shape);
  const SymmetricPoseError e = symmetric_pose_error(r.pose(), truth, SymmetryGroup());
  std::printf("error %a deg %a m, covered %d %d\n", e.rotation_deg, e.translation_m,
              int(r.region.contains_rotation(truth.R)), int(r.region.contains_translation(truth.t)));
  return 0;
}
