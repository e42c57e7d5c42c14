// Compile cost of what a user would write instead: OpenCV's SQPnP pose, and a first-order
// covariance by hand (a 6x6 LDLT of J^T J and a JacobiSVD), with Eigen.
#include <cstdio>
#include <vector>

#include <Eigen/Dense>
#include <opencv2/calib3d.hpp>

int main() {
  std::vector<cv::Point3d> object;
  std::vector<cv::Point2d> image;
  for (int n = 0; n < 9; ++n) {
    const cv::Point3d z(0.03 * (n % 3 - 1), 0.03 * (n / 3 - 1), 0.01 * (n % 2));
    object.push_back(z);
    image.emplace_back(325.3 + 572.4 * z.x / (z.z + 0.8), 242.0 + 573.6 * z.y / (z.z + 0.8));
  }
  const cv::Matx33d K(572.4, 0, 325.3, 0, 573.6, 242.0, 0, 0, 1);
  cv::Mat rvec, tvec;
  cv::solvePnP(object, image, K, cv::noArray(), rvec, tvec, false, cv::SOLVEPNP_SQPNP);
  std::vector<cv::Point2d> projected;
  cv::Mat J;
  cv::projectPoints(object, rvec, tvec, K, cv::noArray(), projected, J);
  Eigen::MatrixXd A(J.rows, 6);
  for (int r = 0; r < J.rows; ++r)
    for (int c = 0; c < 6; ++c) A(r, c) = J.at<double>(r, c);
  const Eigen::Matrix<double, 6, 6> H = A.transpose() * A;
  const Eigen::Matrix<double, 6, 6> cov = H.ldlt().solve(Eigen::Matrix<double, 6, 6>::Identity());
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(cov.topLeftCorner<3, 3>());
  std::printf("largest rotation variance %g\n", svd.singularValues()(0));
  return 0;
}
