// Compile cost: one pose region from predictions, the library's one-class pipeline (the README's
// first program, in a few lines): what a user who calls DeterministicPoseRegion::estimate compiles.
#include <cstdio>
#include <vector>

#include <conformal_pose/pipeline/deterministic_region.hpp>

int main() {
  namespace cp = conformal_pose;
  const cp::PinholeCamera<double> camera(572.4, 573.6, 325.3, 242.0);
  std::vector<Eigen::Vector3d> points;
  cp::KeypointPrediction<double> predictions;
  cp::KeypointRegions<double> regions;
  for (int n = 0; n < 9; ++n) {
    const Eigen::Vector3d z(0.03 * (n % 3 - 1), 0.03 * (n / 3 - 1), 0.01 * (n % 2));
    points.push_back(z);
    const Eigen::Vector2d x = camera(Eigen::Vector3d(z + Eigen::Vector3d(0, 0, 0.8)));
    predictions.emplace_back(x, Eigen::Matrix2d::Identity() * 4.0);
    regions.push_back(cp::KeypointRegion<double>::ball(x, 6.0));
  }
  cp::DeterministicPoseRegion<> pipeline(camera, points);
  const auto& r = pipeline.estimate(predictions, regions);
  std::printf("%s, rotation volume %g deg^3\n", cp::to_string(r.status), r.region.rotation.volume());
  return r.ok() ? 0 : 1;
}
