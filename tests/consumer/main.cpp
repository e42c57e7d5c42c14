// A downstream user's program: calibrate a quantile and build a region from the installed headers.
#include <cstdio>
#include <vector>

#include <conformal_pose/conformal_pose.hpp>

int main() {
  using namespace conformal_pose;
  const auto q = conformal_quantile(std::vector<double>{0.5, 1.5, 1.0, 2.0, 3.0, 2.5, 0.1, 0.7, 1.1}, 0.2);
  const auto region = score_region<MahalanobisScore>(KeypointGaussian<double>(Eigen::Vector2d(1, 2), Eigen::Matrix2d::Identity()), q.quantile);
  std::printf("rank %zu quantile %.2f contains centre %d\n", q.rank, q.quantile, int(region.contains(Eigen::Vector2d(1, 2))));
  return (q.rank == 8 && q.quantile == 2.5 && region.contains(Eigen::Vector2d(1, 2))) ? 0 : 1;
}
