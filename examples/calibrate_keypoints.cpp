// Calibrate keypoint regions on a calibration set, then predict regions for a new image.
// The "detector" here is a stand-in: replace draw() with your network's means and covariances.
#include <cstdio>
#include <random>

#include "conformal_pose/conformal_pose.hpp"

using namespace conformal_pose;

// A detector that is over-confident by 30%: its true error is 1.3x the predicted std.
CalibrationInstance<double> draw(std::mt19937_64& rng) {
  std::normal_distribution<double> g(0.0, 1.0);
  CalibrationInstance<double> inst;
  for (int n = 0; n < 9; ++n) {
    const double sx = 2.0 + n % 3, sy = 1.5 + n % 2;  // predicted std (px), anisotropic
    const Eigen::Vector2d mean(100.0 + 40 * n, 200.0 + 10 * n);
    inst.predictions.emplace_back(mean, Eigen::Vector2d(sx * sx, sy * sy).asDiagonal().toDenseMatrix());
    inst.keypoints_gt.push_back(mean + 1.3 * Eigen::Vector2d(sx * g(rng), sy * g(rng)));
  }
  return inst;
}

int main() {
  std::mt19937_64 rng(7);
  std::vector<CalibrationInstance<double>> calibration;
  for (int i = 0; i < 200; ++i) calibration.push_back(draw(rng));

  const double epsilon = 0.1;
  const KeypointCalibrator<MahalanobisScore> calibrator(epsilon);
  const ConformalQuantile<double> q = calibrator.calibrate(calibration);
  std::printf("n = %zu, rank = %zu, quantile = %.4f (finite: %s)\n", q.n, q.rank, q.quantile, q.finite ? "yes" : "no");
  std::printf("guarantee: P(all keypoints covered) in [%.4f, %.4f)\n", q.coverage_lower, q.coverage_upper);

  // Regions for new images, and how often they really hold every keypoint.
  int covered = 0;
  const int tests = 2000;
  for (int i = 0; i < tests; ++i) {
    const CalibrationInstance<double> image = draw(rng);
    const KeypointRegions<double> regions = calibrator.regions(image.predictions, q);
    covered += all_contained(regions, image.keypoints_gt);
    if (i == 0)
      std::printf("first image, keypoint 0: ellipse with semi-axis up to %.2f px (predicted std %.2f px)\n",
                  regions[0].max_radius(), std::sqrt(image.predictions[0].cov().maxCoeff()));
  }
  // The guarantee is an average over calibration sets; given this one set the coverage is
  // Beta(rank, n + 1 - rank) distributed (Vovk 2012), so a single run can land a little below.
  const double k = double(q.rank), m = double(q.n + 1);
  std::printf("empirical coverage on %d new images: %.4f (target >= %.2f; this calibration set's own coverage "
              "varies with sd %.3f)\n", tests, double(covered) / tests, 1 - epsilon, std::sqrt(k * (m - k) / (m * m * (m + 1))));
  return 0;
}
