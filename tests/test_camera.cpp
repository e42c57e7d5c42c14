// Tests of camera/pinhole.hpp, camera/radial_tangential.hpp and camera/camera_contract.hpp.
#include <cmath>
#include <limits>
#include <random>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>  // test_util.hpp uses Eigen::Quaterniond without including it
#include <unsupported/Eigen/AutoDiff>

#include "conformal_pose/camera/camera_contract.hpp"
#include "conformal_pose/camera/pinhole.hpp"
#include "conformal_pose/camera/radial_tangential.hpp"
#include "test_util.hpp"

#ifdef CONFORMAL_POSE_HAVE_OPENCV
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>
#endif

namespace cp = conformal_pose;

namespace {

using AD3 = Eigen::AutoDiffScalar<Eigen::Vector3d>;

double uniform(std::mt19937_64& rng, double lo, double hi) { return std::uniform_real_distribution<double>(lo, hi)(rng); }

/// A point in front of the camera whose normalized coordinates lie in [-r, r]^2.
Eigen::Vector3d random_point_in_view(std::mt19937_64& rng, double r = 0.6) {
  const double z = uniform(rng, 0.3, 3.0);
  return Eigen::Vector3d(uniform(rng, -r, r) * z, uniform(rng, -r, r) * z, z);
}

/// Typical coefficients of a calibrated wide-ish lens (values of the order OpenCV's calibration
/// sample produces), with nonzero tangential terms so that every term is exercised.
cp::RadialTangentialCamera<double>::Coefficients lens() {
  cp::RadialTangentialCamera<double>::Coefficients d;
  d << -0.28, 0.07, 1.2e-3, -6e-4, 0.02;
  return d;
}

template <class Camera>
Eigen::Matrix<double, 2, 3> numeric_jacobian(const Camera& cam, const Eigen::Vector3d& p, double h) {
  Eigen::Matrix<double, 2, 3> J;
  for (int i = 0; i < 3; ++i) {
    const Eigen::Vector3d e = Eigen::Vector3d::Unit(i) * h;
    J.col(i) = (cam(Eigen::Vector3d(p + e)) - cam(Eigen::Vector3d(p - e))) / (2.0 * h);
  }
  return J;
}

template <class Camera>
Eigen::Matrix<double, 2, 3> autodiff_jacobian(const Camera& cam, const Eigen::Vector3d& p, Eigen::Vector2d* value) {
  Eigen::Matrix<AD3, 3, 1> pa;
  for (int i = 0; i < 3; ++i) pa(i) = AD3(p(i), 3, i);
  const Eigen::Matrix<AD3, 2, 1> uv = cam(pa);
  Eigen::Matrix<double, 2, 3> J;
  for (int r = 0; r < 2; ++r) J.row(r) = uv(r).derivatives().transpose();
  if (value) *value = Eigen::Vector2d(uv(0).value(), uv(1).value());
  return J;
}

struct NotACamera {
  int focal = 1;
};
struct WrongReturnType {
  template <class T>
  Eigen::Matrix<T, 3, 1> operator()(const Eigen::Matrix<T, 3, 1>& p) const {
    return p;
  }
};

}  // namespace

// Every non-template member compiles for both scalars.
template class conformal_pose::PinholeCamera<double>;
template class conformal_pose::PinholeCamera<float>;
template class conformal_pose::RadialTangentialCamera<double>;
template class conformal_pose::RadialTangentialCamera<float>;

// ---------------------------------------------------------------- contract

CONFORMAL_POSE_CHECK_CAMERA(cp::PinholeCamera<double>, double);
CONFORMAL_POSE_CHECK_CAMERA(cp::PinholeCamera<double>, AD3);
CONFORMAL_POSE_CHECK_CAMERA(cp::RadialTangentialCamera<double>, double);
CONFORMAL_POSE_CHECK_CAMERA(cp::RadialTangentialCamera<double>, AD3);

TEST_CASE("is_camera_model_v accepts both cameras and rejects other types", "[camera]") {
  CHECK(cp::is_camera_model_v<cp::PinholeCamera<double>, double>);
  CHECK(cp::is_camera_model_v<cp::PinholeCamera<double>, AD3>);
  CHECK(cp::is_camera_model_v<cp::RadialTangentialCamera<double>, double>);
  CHECK(cp::is_camera_model_v<cp::RadialTangentialCamera<double>, AD3>);
  CHECK(cp::is_camera_model_v<cp::RadialTangentialCamera<float>, float>);
  CHECK_FALSE(cp::is_camera_model_v<NotACamera, double>);
  CHECK_FALSE(cp::is_camera_model_v<int, double>);
}

// Eigen's unconstrained converting constructors make std::is_convertible true for any Matrix
// (3x1 -> 2x1), so the contract compares the decayed return type exactly.
TEST_CASE("is_camera_model_v rejects a functor returning the wrong shape", "[camera]") {
  CHECK_FALSE(cp::is_camera_model_v<WrongReturnType, double>);
}

// ---------------------------------------------------------------- pinhole

TEST_CASE("PinholeCamera: K round trip and construction from parameters", "[camera][pinhole]") {
  Eigen::Matrix3d K;
  K << 572.4114, 0.7, 325.2611, 0, 573.57043, 242.04899, 0, 0, 1;
  const cp::PinholeCamera<double> cam(K);
  CHECK(cam.K() == K);
  CHECK(cam.fx() == K(0, 0));
  CHECK(cam.fy() == K(1, 1));
  CHECK(cam.cx() == K(0, 2));
  CHECK(cam.cy() == K(1, 2));
  CHECK(cam.skew() == K(0, 1));
  const cp::PinholeCamera<double> cam2(K(0, 0), K(1, 1), K(0, 2), K(1, 2), K(0, 1));
  CHECK(cam2.K() == K);
  // Projection is K p / p_z.
  const Eigen::Vector3d p(0.1, -0.2, 1.3);
  const Eigen::Vector3d h = K * p;
  CHECK(cp_test::max_abs_diff(cam(p), Eigen::Vector2d(h(0) / h(2), h(1) / h(2))) < 1e-12);
}

TEST_CASE("PinholeCamera: invalid K throws invalid_argument", "[camera][pinhole]") {
  const Eigen::Matrix3d K = cp_test::linemod_camera().K();
  const double nan = std::numeric_limits<double>::quiet_NaN();
  struct Bad {
    const char* what;
    int r, c;
    double v;
  };
  const Bad bad[] = {
      {"K(1,0) != 0: not upper triangular", 1, 0, 1.0}, {"K(2,0) != 0", 2, 0, 1e-3},
      {"K(2,1) != 0", 2, 1, -2.0},                      {"K(2,2) != 1", 2, 2, 2.0},
      {"fx = 0", 0, 0, 0.0},                             {"fx < 0", 0, 0, -500.0},
      {"fy < 0", 1, 1, -500.0},                          {"NaN principal point", 0, 2, nan},
      {"NaN focal length", 1, 1, nan},                   {"infinite skew", 0, 1, std::numeric_limits<double>::infinity()},
  };
  for (const Bad& b : bad) {
    INFO(b.what);
    Eigen::Matrix3d Kb = K;
    Kb(b.r, b.c) = b.v;
    CHECK_THROWS_AS(cp::PinholeCamera<double>(Kb), cp::invalid_argument);
  }
  CHECK_THROWS_WITH(cp::PinholeCamera<double>(Eigen::Matrix3d(Eigen::Matrix3d::Ones())),
                    Catch::Contains("camera_K"));
  CHECK_THROWS_AS(cp::PinholeCamera<double>(0.0, 500.0, 320.0, 240.0), cp::invalid_argument);
  CHECK_THROWS_AS(cp::PinholeCamera<double>(500.0, nan, 320.0, 240.0), cp::invalid_argument);
  CHECK_NOTHROW(cp::PinholeCamera<double>(K));
}

TEST_CASE("PinholeCamera: jacobian() matches central differences and autodiff", "[camera][pinhole]") {
  auto rng = cp_test::rng_for_test();
  Eigen::Matrix3d K = cp_test::linemod_camera().K();
  K(0, 1) = 1.5;  // exercise the skew column
  const cp::PinholeCamera<double> cam(K);
  for (int k = 0; k < 200; ++k) {
    const Eigen::Vector3d p = random_point_in_view(rng, 1.0);
    const Eigen::Matrix<double, 2, 3> J = cam.jacobian(p);
    // Round-off ~ eps |uv| / h = 2e-16 * 1e3 / 1e-5 ~ 2e-8 px/m, truncation h^2 |pi'''| / 6 with
    // |pi'''| ~ 6 f |x| / z^3 < 1e5 at z >= 0.3: ~2e-6 against entries of ~2000 px/m.
    CHECK(cp_test::near(J, numeric_jacobian(cam, p, 1e-5), 1e-8));
    Eigen::Vector2d uv;
    CHECK(cp_test::near(J, autodiff_jacobian(cam, p, &uv), 1e-14));
    CHECK(cp_test::max_abs_diff(uv, cam(p)) == 0.0);
  }
}

TEST_CASE("PinholeCamera: unproject inverts the projection", "[camera][pinhole]") {
  auto rng = cp_test::rng_for_test();
  Eigen::Matrix3d K = cp_test::linemod_camera().K();
  K(0, 1) = -2.0;
  const cp::PinholeCamera<double> cam(K);
  for (int k = 0; k < 200; ++k) {
    const Eigen::Vector3d p = random_point_in_view(rng, 1.0);
    const Eigen::Vector2d n = cam.unproject(cam(p));
    CHECK(cp_test::max_abs_diff(n, Eigen::Vector2d(p(0) / p(2), p(1) / p(2))) < 1e-14);
    const Eigen::Vector2d uv(uniform(rng, 0, 640), uniform(rng, 0, 480));
    const Eigen::Vector2d m = cam.unproject(uv);
    CHECK(cp_test::max_abs_diff(cam(Eigen::Vector3d(m(0), m(1), 1.0)), uv) < 1e-10);
  }
}

TEST_CASE("in_front is strict positive depth", "[camera]") {
  CHECK(cp::PinholeCamera<double>::in_front(Eigen::Vector3d(0, 0, 1e-9)));
  CHECK_FALSE(cp::PinholeCamera<double>::in_front(Eigen::Vector3d(0, 0, 0)));
  CHECK_FALSE(cp::PinholeCamera<double>::in_front(Eigen::Vector3d(1, 1, -1)));
  CHECK(cp::RadialTangentialCamera<double>::in_front(Eigen::Vector3d(0, 0, 2)));
  CHECK_FALSE(cp::RadialTangentialCamera<double>::in_front(Eigen::Vector3d(0, 0, -2)));
  CHECK_FALSE(cp::RadialTangentialCamera<double>::in_front(
      Eigen::Vector3d(0, 0, std::numeric_limits<double>::quiet_NaN())));
}

// ---------------------------------------------------------------- radial-tangential

TEST_CASE("RadialTangentialCamera: construction and validation", "[camera][radial-tangential]") {
  const cp::PinholeCamera<double> pin = cp_test::linemod_camera();
  const cp::RadialTangentialCamera<double> cam(pin, lens());
  CHECK(cam.K() == pin.K());
  CHECK(cam.coefficients() == lens());
  CHECK(cam.k1() == lens()(0));
  CHECK(cam.k2() == lens()(1));
  CHECK(cam.p1() == lens()(2));
  CHECK(cam.p2() == lens()(3));
  CHECK(cam.k3() == lens()(4));
  CHECK(cp::RadialTangentialCamera<double>(pin.K(), lens()).coefficients() == lens());

  const char* names[] = {"k1", "k2", "p1", "p2", "k3"};
  for (int i = 0; i < 5; ++i) {
    INFO(names[i]);
    auto d = lens();
    d(i) = std::numeric_limits<double>::quiet_NaN();
    CHECK_THROWS_AS(cp::RadialTangentialCamera<double>(pin, d), cp::invalid_argument);
    d(i) = -std::numeric_limits<double>::infinity();
    CHECK_THROWS_WITH(cp::RadialTangentialCamera<double>(pin, d), Catch::Contains(names[i]));
  }
  Eigen::Matrix3d Kbad = pin.K();
  Kbad(1, 0) = 3.0;
  CHECK_THROWS_AS(cp::RadialTangentialCamera<double>(Kbad, lens()), cp::invalid_argument);
  Kbad = pin.K();
  Kbad(0, 0) = -1.0;
  CHECK_THROWS_AS(cp::RadialTangentialCamera<double>(Kbad, lens()), cp::invalid_argument);
}

TEST_CASE("RadialTangentialCamera: zero distortion is the pinhole, and hand-checked values", "[camera][radial-tangential]") {
  auto rng = cp_test::rng_for_test();
  Eigen::Matrix3d K = cp_test::linemod_camera().K();
  K(0, 1) = 0.8;
  const cp::PinholeCamera<double> pin(K);
  const cp::RadialTangentialCamera<double> cam(pin, cp::RadialTangentialCamera<double>::Coefficients::Zero());
  for (int k = 0; k < 100; ++k) {
    const Eigen::Vector3d p = random_point_in_view(rng);
    CHECK(cp_test::max_abs_diff(cam(p), pin(p)) < 1e-12);
  }
  // Unit K, one coefficient at a time, at (x, y) = (0.5, 0.25) (r2 = 0.3125), Z = 2:
  const Eigen::Vector3d p(1.0, 0.5, 2.0);
  const cp::PinholeCamera<double> unit;
  auto only = [&](int i, double v) {
    cp::RadialTangentialCamera<double>::Coefficients d = cp::RadialTangentialCamera<double>::Coefficients::Zero();
    d(i) = v;
    return cp::RadialTangentialCamera<double>(unit, d)(p);
  };
  const double r2 = 0.3125;
  CHECK(cp_test::max_abs_diff(only(0, 0.1), Eigen::Vector2d(0.5, 0.25) * (1 + 0.1 * r2)) < 1e-15);
  CHECK(cp_test::max_abs_diff(only(1, 0.1), Eigen::Vector2d(0.5, 0.25) * (1 + 0.1 * r2 * r2)) < 1e-15);
  CHECK(cp_test::max_abs_diff(only(4, 0.1), Eigen::Vector2d(0.5, 0.25) * (1 + 0.1 * r2 * r2 * r2)) < 1e-15);
  // p1: x' = x + 2 p1 x y, y' = y + p1 (r2 + 2 y^2); p2: x' = x + p2 (r2 + 2 x^2), y' = y + 2 p2 x y.
  CHECK(cp_test::max_abs_diff(only(2, 0.1), Eigen::Vector2d(0.5 + 0.2 * 0.125, 0.25 + 0.1 * (r2 + 0.125))) < 1e-15);
  CHECK(cp_test::max_abs_diff(only(3, 0.1), Eigen::Vector2d(0.5 + 0.1 * (r2 + 0.5), 0.25 + 0.2 * 0.125)) < 1e-15);
}

#ifdef CONFORMAL_POSE_HAVE_OPENCV
TEST_CASE("RadialTangentialCamera matches cv::projectPoints", "[camera][radial-tangential][opencv]") {
  auto rng = cp_test::rng_for_test();
  const cp::PinholeCamera<double> pin = cp_test::linemod_camera();
  const auto d = lens();
  const cp::RadialTangentialCamera<double> cam(pin, d);

  std::vector<cv::Point3d> pts;
  for (int k = 0; k < 500; ++k) {
    const Eigen::Vector3d p = random_point_in_view(rng, 0.7);
    pts.emplace_back(p(0), p(1), p(2));
  }
  cv::Mat K(3, 3, CV_64F), dist(1, 5, CV_64F);
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) K.at<double>(r, c) = pin.K()(r, c);
  for (int i = 0; i < 5; ++i) dist.at<double>(0, i) = d(i);
  const cv::Mat rvec = cv::Mat::zeros(3, 1, CV_64F), tvec = cv::Mat::zeros(3, 1, CV_64F);
  std::vector<cv::Point2d> uv_cv;
  cv::projectPoints(pts, rvec, tvec, K, dist, uv_cv);
  REQUIRE(uv_cv.size() == pts.size());
  double worst = 0.0;
  for (std::size_t k = 0; k < pts.size(); ++k) {
    const Eigen::Vector2d uv = cam(Eigen::Vector3d(pts[k].x, pts[k].y, pts[k].z));
    worst = std::max(worst, cp_test::max_abs_diff(uv, Eigen::Vector2d(uv_cv[k].x, uv_cv[k].y)));
  }
  INFO("worst |ours - OpenCV| = " << worst << " px");
  // Same formula evaluated in double with a different operation order: ~1e-13 px at ~1e3 px.
  CHECK(worst < 1e-11);
  // Distortion is not negligible at these points, so the agreement above is not vacuous.
  double moved = 0.0;
  for (const auto& q : pts) moved = std::max(moved, (cam(Eigen::Vector3d(q.x, q.y, q.z)) - pin(Eigen::Vector3d(q.x, q.y, q.z))).norm());
  CHECK(moved > 10.0);
}
#endif

TEST_CASE("RadialTangentialCamera: autodiff passes and its Jacobian matches central differences and jacobian()",
          "[camera][radial-tangential]") {
  auto rng = cp_test::rng_for_test();
  Eigen::Matrix3d K = cp_test::linemod_camera().K();
  K(0, 1) = 1.2;
  const cp::RadialTangentialCamera<double> cam(K, lens());
  for (int k = 0; k < 200; ++k) {
    const Eigen::Vector3d p = random_point_in_view(rng, 0.7);
    Eigen::Vector2d uv;
    const Eigen::Matrix<double, 2, 3> Jad = autodiff_jacobian(cam, p, &uv);
    CHECK(cp_test::max_abs_diff(uv, cam(p)) < 1e-12);
    // Error budget as for the pinhole: ~1e-6 absolute against entries of ~2000 px/m.
    CHECK(cp_test::near(Jad, numeric_jacobian(cam, p, 1e-5), 1e-8));
    CHECK(cp_test::near(cam.jacobian(p), Jad, 1e-13));
  }
}

TEST_CASE("RadialTangentialCamera<float> agrees with double", "[camera][radial-tangential]") {
  auto rng = cp_test::rng_for_test();
  const cp::RadialTangentialCamera<double> cd(cp_test::linemod_camera(), lens());
  const cp::RadialTangentialCamera<float> cf(cp::PinholeCamera<float>(cp_test::linemod_camera().K().cast<float>()),
                                             lens().cast<float>());
  for (int k = 0; k < 100; ++k) {
    const Eigen::Vector3d p = random_point_in_view(rng, 0.7);
    // float: ~1e-7 relative of ~600 px.
    CHECK(cp_test::max_abs_diff(cf(Eigen::Vector3f(p.cast<float>())).cast<double>(), cd(p)) < 5e-4);
  }
}
