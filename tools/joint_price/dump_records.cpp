// Dumps the tangent-chart pose records (valid, 6-D error, 6x6 Sigma_y) of every calibration and test
// image of the LM-O or SPEED replica, seeds S0..S1, as rows of 46 doubles:
//   seed, split, role (0 calibration, 1 test), valid, d[6] (deg, m), Sigma_y[36] (row-major).
// Build and run (from the repository root; not part of the CMake build):
//   g++ -std=c++17 -O2 -Iinclude -I/usr/include/eigen3 tools/joint_price/dump_records.cpp -o /tmp/dump_records
//   /tmp/dump_records lmo 1 20 /tmp/lmo.bin && python3 tools/joint_price/joint_price.py /tmp/lmo.bin
#include <cstdio>
#include <cstdlib>
#include <string>
#include "../../examples/evaluation/methods.hpp"
namespace cp = conformal_pose;
namespace ev = conformal_pose::evaluation;
int main(int argc, char** argv) {
  const std::string ds = argv[1];
  const int s0 = std::atoi(argv[2]), s1 = std::atoi(argv[3]);
  FILE* f = std::fopen(argv[4], "wb");
  cp_eval::EvaluationOptions o;
  for (int seed = s0; seed <= s1; ++seed) {
    const auto splits = ds == "lmo" ? ev::make_lmo_replica(seed) : ev::make_speed_replica(seed);
    for (std::size_t k = 0; k < splits.size(); ++k) {
      const auto& sp = splits[k];
      const auto inst = cp_eval::impl::calibration_instances(sp.calibration);
      const double q = cp::KeypointCalibrator<cp::MahalanobisScore>(0.1).calibrate(inst).quantile;
      auto est = cp_eval::impl::make_estimator(sp, sp.calibration.front(), o);
      for (int role = 0; role < 2; ++role) {
        const auto& ims = role == 0 ? sp.calibration : sp.test;
        for (const auto& im : ims) {
          const auto regions = cp_eval::impl::keypoint_regions<cp::MahalanobisScore>(im.predictions, q);
          const cp::PoseSolution& s = est.estimate(im.predictions);
          const auto r = cp::pose_calibration_record<cp::Tangent>(s, regions, im.pose_gt);
          double row[4 + 6 + 36];
          row[0] = seed; row[1] = double(k); row[2] = role; row[3] = r.valid ? 1 : 0;
          const auto d = r.error();
          const auto S = r.pose_shape();
          for (int i = 0; i < 6; ++i) row[4 + i] = d(i);
          for (int i = 0; i < 36; ++i) row[10 + i] = S(i / 6, i % 6);
          std::fwrite(row, sizeof(double), 46, f);
        }
      }
    }
  }
  std::fclose(f);
}
