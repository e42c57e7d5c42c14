// Tests of pnp/epnp.hpp: exact recovery (non-planar and planar), agreement with OpenCV's EPnP
// under noise, statuses on degenerate input, weights, and the small linear-algebra helpers.
#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <vector>

#include <Eigen/Cholesky>     // the oracles of the small solves: Eigen's LLT and LDLT,
#include <Eigen/Eigenvalues>  // its symmetric eigen-solver,
#include <Eigen/Geometry>     // (test_util.hpp uses Eigen::Quaterniond without including it)
#include <Eigen/SVD>          // and its SVD
#include <catch2/catch.hpp>

#include "conformal_pose/pnp/epnp.hpp"
#include "conformal_pose/pnp/initializers.hpp"
#include "conformal_pose/propagation/ellipsoid.hpp"
#include "test_util.hpp"

#ifdef CONFORMAL_POSE_HAVE_OPENCV
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>
#endif

namespace cp = conformal_pose;

namespace {

using Vec3 = Eigen::Vector3d;
using Vec2 = Eigen::Vector2d;

double rotation_error(const cp::Pose<double>& a, const cp::Pose<double>& b) { return cp::rotation_angle<double>(a.R, b.R); }
double translation_error(const cp::Pose<double>& a, const cp::Pose<double>& b) { return (a.t - b.t).norm(); }

/// Coplanar points: a square of half-size `half` in a random plane through a random offset,
/// the object 1 m away, every point in front of the camera.
cp_test::Scene planar_scene(std::mt19937_64& rng, int N, const cp::PinholeCamera<double>& cam, double half = 0.1) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const Eigen::Matrix3d plane = cp_test::random_rotation(rng);
  const Vec3 offset(0.05 * u(rng), 0.05 * u(rng), 0.05 * u(rng));
  cp_test::Scene s;
  s.pose.R = cp_test::random_rotation(rng);
  s.pose.t = Vec3(0.1 * u(rng), 0.1 * u(rng), 1.0);
  for (int n = 0; n < N; ++n) {
    const Vec3 p = offset + plane * Vec3(half * u(rng), half * u(rng), 0.0);
    s.points_obj.push_back(p);
    s.keypoints.push_back(cam(Vec3(s.pose.transform(p))));
  }
  return s;
}

std::vector<Vec2> add_noise(std::mt19937_64& rng, const std::vector<Vec2>& px, double sigma) {
  std::normal_distribution<double> g(0.0, sigma);
  std::vector<Vec2> out = px;
  for (Vec2& x : out) x += Vec2(g(rng), g(rng));
  return out;
}

}  // namespace

TEST_CASE("epnp recovers the exact pose of non-planar scenes", "[epnp]") {
  auto rng = cp_test::rng_for_test();
  const auto cam = cp_test::linemod_camera();
  for (int N : {4, 6, 9, 32, 256}) {
    double worst_R = 0.0, worst_t = 0.0, worst_rms = 0.0;
    for (int s = 0; s < 100; ++s) {
      const cp_test::Scene sc = cp_test::random_scene(rng, N, cam);
      const cp::EpnpResult<double> r = cp::epnp(cam, sc.points_obj, sc.keypoints);
      REQUIRE(r.status == cp::PnpStatus::Success);
      REQUIRE_FALSE(r.planar);
      worst_R = std::max(worst_R, rotation_error(r.pose, sc.pose));
      worst_t = std::max(worst_t, translation_error(r.pose, sc.pose));
      worst_rms = std::max(worst_rms, static_cast<double>(r.reprojection_rms_px));
    }
    INFO("N = " << N << ": worst rotation " << worst_R << " rad, translation " << worst_t << " m, rms " << worst_rms);
    CHECK(worst_R < 1e-9);
    CHECK(worst_t < 1e-9);
    CHECK(worst_rms < 1e-6);
  }
}

TEST_CASE("epnp recovers the exact pose of planar scenes with three control points", "[epnp]") {
  auto rng = cp_test::rng_for_test();
  const auto cam = cp_test::linemod_camera();
  for (int N : {4, 5, 9, 64}) {
    double worst_R = 0.0, worst_t = 0.0;
    for (int s = 0; s < 100; ++s) {
      const cp_test::Scene sc = planar_scene(rng, N, cam);
      const cp::EpnpResult<double> r = cp::epnp(cam, sc.points_obj, sc.keypoints);
      REQUIRE(r.status == cp::PnpStatus::Success);
      REQUIRE(r.planar);
      worst_R = std::max(worst_R, rotation_error(r.pose, sc.pose));
      worst_t = std::max(worst_t, translation_error(r.pose, sc.pose));
    }
    INFO("N = " << N << ": worst rotation " << worst_R << " rad, translation " << worst_t << " m");
    CHECK(worst_R < 1e-9);
    CHECK(worst_t < 1e-9);
  }
}

TEST_CASE("epnp honours skewed cameras and far-from-origin object frames", "[epnp]") {
  auto rng = cp_test::rng_for_test();
  const cp::PinholeCamera<double> cam(800.0, 760.0, 300.0, 250.0, 3.5);
  for (int s = 0; s < 50; ++s) {
    cp_test::Scene sc = cp_test::random_scene(rng, 9, cam);
    // Shift the object frame by 100 m: p' = p + d, t' = t - R d keeps the camera points.
    const Vec3 d(100.0, -40.0, 70.0);
    for (Vec3& p : sc.points_obj) p += d;
    sc.pose.t -= sc.pose.R * d;
    const cp::EpnpResult<double> r = cp::epnp(cam, sc.points_obj, sc.keypoints);
    REQUIRE(r.ok());
    CHECK(rotation_error(r.pose, sc.pose) < 1e-9);
    CHECK(translation_error(r.pose, sc.pose) < 1e-7);  // |t| ~ 130 m: 1e-9 relative
  }
}

#ifdef CONFORMAL_POSE_HAVE_OPENCV
TEST_CASE("epnp under pixel noise is as accurate as OpenCV's EPnP (IPPE when planar)", "[epnp][opencv]") {
  auto rng = cp_test::rng_for_test();
  const auto cam = cp_test::linemod_camera();
  cv::Mat K(3, 3, CV_64F);
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) K.at<double>(r, c) = cam.K()(r, c);
  struct Case {
    int N;
    bool planar;
  };
  for (const Case cs : {Case{6, false}, Case{9, false}, Case{32, false}, Case{9, true}, Case{32, true}}) {
    double ours_R = 0.0, ours_t = 0.0, cv_R = 0.0, cv_t = 0.0;
    const int scenes = 200;
    for (int s = 0; s < scenes; ++s) {
      const cp_test::Scene sc = cs.planar ? planar_scene(rng, cs.N, cam) : cp_test::random_scene(rng, cs.N, cam);
      const std::vector<Vec2> noisy = add_noise(rng, sc.keypoints, 1.0);
      const cp::EpnpResult<double> r = cp::epnp(cam, sc.points_obj, noisy);
      REQUIRE(r.ok());
      ours_R += rotation_error(r.pose, sc.pose) / scenes;
      ours_t += translation_error(r.pose, sc.pose) / scenes;

      std::vector<cv::Point3d> obj;
      std::vector<cv::Point2d> img;
      for (int i = 0; i < cs.N; ++i) {
        obj.emplace_back(sc.points_obj[static_cast<std::size_t>(i)](0), sc.points_obj[static_cast<std::size_t>(i)](1),
                         sc.points_obj[static_cast<std::size_t>(i)](2));
        img.emplace_back(noisy[static_cast<std::size_t>(i)](0), noisy[static_cast<std::size_t>(i)](1));
      }
      cv::Mat rvec, tvec, Rcv;
      // OpenCV 4.6's EPnP breaks down on coplanar points (mean errors ~1 rad, measured), so the
      // planar reference is its planar solver IPPE (Collins & Bartoli 2014).
      REQUIRE(cv::solvePnP(obj, img, K, cv::Mat(), rvec, tvec, false, cs.planar ? cv::SOLVEPNP_IPPE : cv::SOLVEPNP_EPNP));
      cv::Rodrigues(rvec, Rcv);
      cp::Pose<double> pcv;
      for (int i = 0; i < 3; ++i) {
        for (int j = 0; j < 3; ++j) pcv.R(i, j) = Rcv.at<double>(i, j);
        pcv.t(i) = tvec.at<double>(i);
      }
      cv_R += rotation_error(pcv, sc.pose) / scenes;
      cv_t += translation_error(pcv, sc.pose) / scenes;
    }
    INFO("N = " << cs.N << (cs.planar ? " planar, vs IPPE" : ", vs EPnP") << ": mean rotation error ours " << ours_R << " OpenCV "
                << cv_R << " rad; translation ours " << ours_t << " OpenCV " << cv_t << " m");
    CHECK(cv_R > 1e-4);  // the noise is felt, so the comparison means something
    CHECK(ours_R < 2.0 * cv_R + 1e-4);
    CHECK(ours_t < 2.0 * cv_t + 1e-4);
  }
}
#endif

TEST_CASE("epnp reports degenerate input through its status", "[epnp]") {
  auto rng = cp_test::rng_for_test();
  const auto cam = cp_test::linemod_camera();
  const cp_test::Scene sc = cp_test::random_scene(rng, 8, cam);
  REQUIRE(cp::epnp(cam, sc.points_obj, sc.keypoints).ok());  // each change below is what breaks it

  {
    const std::vector<Vec3> p3(sc.points_obj.begin(), sc.points_obj.begin() + 3);
    const std::vector<Vec2> x3(sc.keypoints.begin(), sc.keypoints.begin() + 3);
    CHECK(cp::epnp(cam, p3, x3).status == cp::PnpStatus::TooFewPoints);
    CHECK(cp::epnp(cam, std::vector<Vec3>{}, std::vector<Vec2>{}).status == cp::PnpStatus::TooFewPoints);
  }
  {
    std::vector<Vec3> pts = sc.points_obj;
    pts[3](1) = std::numeric_limits<double>::quiet_NaN();
    CHECK(cp::epnp(cam, pts, sc.keypoints).status == cp::PnpStatus::NonFiniteInput);
    std::vector<Vec2> px = sc.keypoints;
    px[5](0) = std::numeric_limits<double>::infinity();
    CHECK(cp::epnp(cam, sc.points_obj, px).status == cp::PnpStatus::NonFiniteInput);
  }
  {
    std::vector<Vec3> line;
    std::vector<Vec2> px;
    for (int i = 0; i < 8; ++i) {
      line.push_back(Vec3(0.02 * i - 0.07, 0.01 * i, -0.005 * i));
      px.push_back(cam(Vec3(sc.pose.transform(line.back()))));
    }
    CHECK(cp::epnp(cam, line, px).status == cp::PnpStatus::DegenerateGeometry);
    const std::vector<Vec3> same(8, sc.points_obj[0]);
    CHECK(cp::epnp(cam, same, sc.keypoints).status == cp::PnpStatus::DegenerateGeometry);
  }
  {
    // The object straddles the camera plane: the exact pose has points behind the camera.
    cp_test::Scene s2 = cp_test::random_scene(rng, 12, cam, 0.3, 0.05);
    const cp::EpnpResult<double> r = cp::epnp(cam, s2.points_obj, s2.keypoints);
    bool behind = false;
    for (const Vec3& p : s2.points_obj) behind = behind || s2.pose.transform(p)(2) <= 0.0;
    REQUIRE(behind);
    CHECK(r.status == cp::PnpStatus::PointBehindCamera);
  }
  {
    std::vector<double> w(8, 1.0);
    w[0] = w[1] = w[2] = w[3] = w[4] = 0.0;  // three left
    CHECK(cp::epnp(cam, sc.points_obj, sc.keypoints, &w).status == cp::PnpStatus::TooFewPoints);
  }
}

TEST_CASE("epnp throws on misuse", "[epnp]") {
  auto rng = cp_test::rng_for_test();
  const auto cam = cp_test::linemod_camera();
  const cp_test::Scene sc = cp_test::random_scene(rng, 6, cam);
  std::vector<Vec2> px5(sc.keypoints.begin(), sc.keypoints.begin() + 5);
  CHECK_THROWS_AS(cp::epnp(cam, sc.points_obj, px5), cp::invalid_argument);
  std::vector<double> w(6, 1.0);
  CHECK_NOTHROW(cp::epnp(cam, sc.points_obj, sc.keypoints, &w));
  w[2] = -0.5;
  CHECK_THROWS_AS(cp::epnp(cam, sc.points_obj, sc.keypoints, &w), cp::invalid_argument);
  w[2] = std::numeric_limits<double>::quiet_NaN();
  CHECK_THROWS_AS(cp::epnp(cam, sc.points_obj, sc.keypoints, &w), cp::invalid_argument);
  std::vector<double> w5(5, 1.0);
  CHECK_THROWS_AS(cp::epnp(cam, sc.points_obj, sc.keypoints, &w5), cp::invalid_argument);
  CHECK_THROWS_AS(cp::epnp<double>(cam, nullptr, nullptr, 6), cp::invalid_argument);
}

TEST_CASE("epnp weights: a down-weighted outlier barely moves the pose", "[epnp]") {
  auto rng = cp_test::rng_for_test();
  const auto cam = cp_test::linemod_camera();
  double unweighted_R = 0.0, weighted_R = 0.0, unweighted_t = 0.0, weighted_t = 0.0;
  const int scenes = 50;
  for (int s = 0; s < scenes; ++s) {
    const cp_test::Scene sc = cp_test::random_scene(rng, 12, cam);
    std::vector<Vec2> px = add_noise(rng, sc.keypoints, 0.5);
    px[7] += Vec2(40.0, -30.0);  // a gross outlier
    std::vector<double> w(12, 1.0);
    const cp::EpnpResult<double> plain = cp::epnp(cam, sc.points_obj, px, &w);
    w[7] = 1e-3;
    const cp::EpnpResult<double> weighted = cp::epnp(cam, sc.points_obj, px, &w);
    REQUIRE(plain.ok());
    REQUIRE(weighted.ok());
    unweighted_R += rotation_error(plain.pose, sc.pose) / scenes;
    weighted_R += rotation_error(weighted.pose, sc.pose) / scenes;
    unweighted_t += translation_error(plain.pose, sc.pose) / scenes;
    weighted_t += translation_error(weighted.pose, sc.pose) / scenes;
  }
  INFO("mean rotation error unweighted " << unweighted_R << " weighted " << weighted_R << "; translation "
                                         << unweighted_t << " vs " << weighted_t);
  CHECK(unweighted_R > 3.0 * weighted_R);
  CHECK(unweighted_t > 3.0 * weighted_t);
}

TEST_CASE("epnp weights: zero weight removes a point, uniform weights change nothing", "[epnp]") {
  auto rng = cp_test::rng_for_test();
  const auto cam = cp_test::linemod_camera();
  for (int s = 0; s < 30; ++s) {
    const cp_test::Scene sc = cp_test::random_scene(rng, 10, cam);
    // Exact keypoints but one gross outlier: with its weight 0 the pose is exact again.
    std::vector<Vec2> px = sc.keypoints;
    px[4] += Vec2(25.0, 10.0);
    std::vector<double> w(10, 1.0);
    const cp::EpnpResult<double> plain = cp::epnp(cam, sc.points_obj, px, &w);
    w[4] = 0.0;
    const cp::EpnpResult<double> zero = cp::epnp(cam, sc.points_obj, px, &w);
    REQUIRE(plain.ok());
    REQUIRE(zero.ok());
    CHECK(rotation_error(plain.pose, sc.pose) > 1e-4);
    CHECK(rotation_error(zero.pose, sc.pose) < 1e-9);
    CHECK(translation_error(zero.pose, sc.pose) < 1e-9);
    CHECK(zero.reprojection_rms_px < 1e-6);  // the weighted RMS does not see the outlier

    // Scaling every weight by the same factor changes no equation's relative weight.
    const std::vector<Vec2> noisy = add_noise(rng, px, 1.0);
    const std::vector<double> uniform(10, 3.7);
    const cp::EpnpResult<double> a = cp::epnp(cam, sc.points_obj, noisy);
    const cp::EpnpResult<double> b = cp::epnp(cam, sc.points_obj, noisy, &uniform);
    CHECK(rotation_error(a.pose, b.pose) < 1e-10);
    CHECK(translation_error(a.pose, b.pose) < 1e-10);
    CHECK(a.reprojection_rms_px == Approx(b.reprojection_rms_px).epsilon(1e-9));
  }
}

TEST_CASE("epnp float instantiation recovers the pose at float precision, and so do the float initializers", "[epnp][float]") {
  auto rng = cp_test::rng_for_test();
  const auto cam = cp_test::linemod_camera();
  const cp::PinholeCamera<float> camf(float(cam.fx()), float(cam.fy()), float(cam.cx()), float(cam.cy()));
  std::vector<double> errors;
  for (int s = 0; s < 100; ++s) {
    const cp_test::Scene sc = cp_test::random_scene(rng, 16, cam);
    std::vector<Eigen::Vector3f> pf;
    std::vector<Eigen::Vector2f> xf;
    for (std::size_t i = 0; i < sc.points_obj.size(); ++i) {
      pf.push_back(sc.points_obj[i].cast<float>());
      xf.push_back(sc.keypoints[i].cast<float>());
    }
    const cp::EpnpResult<float> r = cp::epnp(camf, pf, xf);
    REQUIRE(r.ok());
    // The float initializers: the same solve as epnp() (object frame precomputed), and through a
    // distortion-free radial-tangential camera the same pose to float rounding of the undistortion.
    cp::BasicEpnpInitializer<float> init(camf, pf);
    cp::BasicUndistortedEpnpInitializer<float> undistorted(
        cp::RadialTangentialCamera<float>(camf, cp::RadialTangentialCamera<float>::Coefficients::Zero()), pf);
    cp::Pose<float> p, q;
    const char* message = nullptr;
    REQUIRE(init.initialize(xf.data(), nullptr, xf.size(), p, message) == cp::PnpStatus::Success);
    CHECK(p.R == r.pose.R);
    CHECK(p.t == r.pose.t);
    REQUIRE(undistorted.initialize(xf.data(), nullptr, xf.size(), q, message) == cp::PnpStatus::Success);
    CHECK((q.R - p.R).cwiseAbs().maxCoeff() < 1e-4f);
    const cp::Pose<double> pd = r.pose.cast<double>();
    errors.push_back(std::max(rotation_error(pd, sc.pose), translation_error(pd, sc.pose)));
  }
  std::sort(errors.begin(), errors.end());
  INFO("median " << errors[errors.size() / 2] << ", max " << errors.back());
  // float eps 1.2e-7 amplified by EPnP's conditioning (~1e2 for a 0.1 m object at 1 m).
  CHECK(errors[errors.size() / 2] < 1e-4);
  CHECK(errors.back() < 1e-3);
}

namespace {
// The closest proper rotation by Eigen's SVD: U diag(1, 1, det(U V^T)) V^T.
Eigen::Matrix3d closest_rotation_by_svd(const Eigen::Matrix3d& M) {
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(M, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d D = Eigen::Matrix3d::Identity();
  if ((svd.matrixU() * svd.matrixV().transpose()).determinant() < 0.0) D(2, 2) = -1.0;
  return svd.matrixU() * D * svd.matrixV().transpose();
}
template <int D>
Eigen::Matrix<double, D, D> random_spd(std::mt19937_64& rng, int rank = D) {
  std::normal_distribution<double> g(0.0, 1.0);
  Eigen::Matrix<double, D, D> M = Eigen::Matrix<double, D, D>::Zero();
  for (int c = 0; c < rank; ++c)
    for (int r = 0; r < D; ++r) M(r, c) = g(rng);
  return M * M.transpose();
}
}  // namespace

TEST_CASE("small symmetric helpers against Eigen: Jacobi eigenvalues, Cholesky, pivoted LDL^T", "[epnp]") {
  auto rng = cp_test::rng_for_test();
  std::normal_distribution<double> g(0.0, 1.0);
  for (int s = 0; s < 100; ++s) {
    // Jacobi at D = 3 and 6 (the ellipsoids, the IFT's exact condition number, the joint region),
    // reading the lower triangle only, as Eigen's solver does.
    Eigen::Matrix<double, 6, 6> A6 = random_spd<6>(rng);
    A6.diagonal() *= 1.0 + s;  // some spread of scales
    Eigen::Matrix<double, 6, 6> garbage = A6;
    garbage.triangularView<Eigen::StrictlyUpper>().setConstant(1e300);
    Eigen::Matrix<double, 6, 1> v6;
    Eigen::Matrix<double, 6, 6> q6;
    cp::detail::symmetric_eigen_jacobi<double, 6>(garbage, v6, q6);
    const Eigen::SelfAdjointEigenSolver<Eigen::Matrix<double, 6, 6>> es6(A6, Eigen::EigenvaluesOnly);
    CHECK(cp_test::max_abs_diff(v6, es6.eigenvalues()) <= 1e-12 * es6.eigenvalues()(5));
    const Eigen::Matrix3d A3 = random_spd<3>(rng);
    Eigen::Vector3d v3;
    Eigen::Matrix3d q3;
    cp::detail::symmetric_eigen_jacobi<double, 3>(A3, v3, q3);
    const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es3(A3, Eigen::EigenvaluesOnly);
    CHECK(cp_test::max_abs_diff(v3, es3.eigenvalues()) <= 1e-13 * es3.eigenvalues()(2));

    // Cholesky with its inverse factor, against Eigen's LLT; a matrix that is not positive
    // definite is refused.
    Eigen::Matrix<double, 6, 6> L, L_inv;
    REQUIRE(cp::detail::cholesky_lower<double, 6>(A6, L, L_inv));
    const Eigen::LLT<Eigen::Matrix<double, 6, 6>> llt(A6);
    const Eigen::Matrix<double, 6, 6> L_eigen = llt.matrixL();
    CHECK(cp_test::max_abs_diff(L, L_eigen) <= 1e-12 * L_eigen.cwiseAbs().maxCoeff());
    CHECK(cp_test::near(L * L_inv, Eigen::Matrix<double, 6, 6>::Identity(), 1e-10));
    const Eigen::Matrix<double, 6, 6> singular = random_spd<6>(rng, 5) - 1e-3 * Eigen::Matrix<double, 6, 6>::Identity();
    CHECK_FALSE(cp::detail::cholesky_lower<double, 6>(singular, L, L_inv));

    // Pivoted LDL^T: Eigen's LDLT answer on a definite system; on a semi-definite one (rank 4 of
    // 6, the right-hand side in the range) an exact solution, finite, as Eigen's LDLT also gives.
    Eigen::Matrix<double, 6, 1> b, x;
    for (int i = 0; i < 6; ++i) b(i) = g(rng);
    cp::detail::solve_symmetric_pivoted<double, 6>(A6, b, x);
    const Eigen::Matrix<double, 6, 1> x_eigen = A6.ldlt().solve(b);
    CHECK(cp_test::max_abs_diff(x, x_eigen) <= 1e-9 * x_eigen.cwiseAbs().maxCoeff());
    const Eigen::Matrix<double, 6, 6> psd = random_spd<6>(rng, 4);
    const Eigen::Matrix<double, 6, 1> in_range = psd * b;
    cp::detail::solve_symmetric_pivoted<double, 6>(psd, in_range, x);
    REQUIRE(cp::all_finite(x));
    CHECK((psd * x - in_range).norm() <= 1e-9 * in_range.norm());
    CHECK((psd * psd.ldlt().solve(in_range) - in_range).norm() <= 1e-9 * in_range.norm());
  }
  // The null space gets 0: diag(2, 0, 5) x = (2, 7, 5) gives (1, 0, 1), as Eigen's LDLT does.
  Eigen::Vector3d x;
  cp::detail::solve_symmetric_pivoted<double, 3>(Eigen::Vector3d(2.0, 0.0, 5.0).asDiagonal().toDenseMatrix(),
                                                 Eigen::Vector3d(2.0, 7.0, 5.0), x);
  CHECK(x == Eigen::Vector3d(1.0, 0.0, 1.0));
  CHECK(Eigen::Matrix3d(Eigen::Vector3d(2.0, 0.0, 5.0).asDiagonal()).ldlt().solve(Eigen::Vector3d(2.0, 7.0, 5.0)) ==
        Eigen::Vector3d(1.0, 0.0, 1.0));
  // A NaN is not a zero pivot: it reaches x, and an ellipsoid of that shape contains nothing.
  Eigen::Matrix3d with_nan = Eigen::Matrix3d::Identity();
  with_nan(2, 2) = std::numeric_limits<double>::quiet_NaN();
  cp::detail::solve_symmetric_pivoted<double, 3>(with_nan, Eigen::Vector3d(1.0, 1.0, 1.0), x);
  CHECK(x.array().isNaN().all());
  cp::Ellipsoid3 e;
  e.shape = with_nan;
  CHECK(std::isnan(e.mahalanobis_squared(Eigen::Vector3d(0.1, 0.0, 0.0))));
  CHECK_FALSE(e.contains_offset(Eigen::Vector3d(0.1, 0.0, 0.0)));
}

TEST_CASE("epnp helpers: Jacobi eigen-decomposition and the det-corrected rigid-fit rotation", "[epnp]") {
  auto rng = cp_test::rng_for_test();
  std::normal_distribution<double> g(0.0, 1.0);
  // The closest rotation of 0 is taken as the identity; of a non-finite matrix, NaN.
  CHECK(cp::project_to_so3(Eigen::Matrix3d::Zero().eval()) == Eigen::Matrix3d::Identity());
  Eigen::Matrix3d with_nan = Eigen::Matrix3d::Identity();
  with_nan(1, 2) = std::numeric_limits<double>::quiet_NaN();
  CHECK(cp::project_to_so3(with_nan).array().isNaN().all());
  for (int s = 0; s < 200; ++s) {
    Eigen::Matrix4d M;
    for (int i = 0; i < 16; ++i) M(i) = g(rng);
    const Eigen::Matrix4d A = M * M.transpose();
    Eigen::Vector4d values;
    Eigen::Matrix4d vectors;
    cp::detail::symmetric_eigen_jacobi<double, 4>(A, values, vectors);
    CHECK(cp_test::near(vectors * values.asDiagonal() * vectors.transpose(), A, 1e-12));
    CHECK(cp_test::near(vectors.transpose() * vectors, Eigen::Matrix4d::Identity(), 1e-12));
    for (int i = 0; i < 3; ++i) CHECK(values(i) <= values(i + 1));

    // Full rank with either determinant sign, and rank 2 (coplanar points): Horn's quaternion
    // path (closed form, and project_to_so3's Jacobi) must give the SVD's det-corrected answer.
    Eigen::Matrix3d H;
    for (int i = 0; i < 9; ++i) H(i) = g(rng);
    const Eigen::Matrix3d H2 = H * Eigen::Vector3d(1.0, 0.5, 0.0).asDiagonal();  // rank 2
    for (const Eigen::Matrix3d& X : {H, Eigen::Matrix3d(-H), H2, Eigen::Matrix3d(-H2)}) {
      const Eigen::Matrix3d R = cp::detail::rotation_from_cross_covariance(X);
      const Eigen::Matrix3d R_svd = closest_rotation_by_svd(X);
      CHECK(cp_test::max_abs_diff(R, R_svd) < 1e-9);
      CHECK(R.determinant() == Approx(1.0).margin(1e-12));
      const Eigen::Matrix3d P = cp::project_to_so3(X);
      CHECK(cp_test::max_abs_diff(P, R_svd) < 1e-9);
      CHECK(cp_test::near(P.transpose() * P, Eigen::Matrix3d::Identity(), 1e-13));
      CHECK(P.determinant() == Approx(1.0).margin(1e-12));
    }
  }
}

TEST_CASE("EpnpInitializer, with the object frame computed once, gives epnp()'s result to the bit", "[epnp]") {
  // The initializer keeps the centroid, scatter and principal axes of its object points from its
  // constructor instead of recomputing them per call: the same arithmetic, so the same bits, for
  // non-planar and planar objects, with and without weights, and the same statuses and messages.
  auto rng = cp_test::rng_for_test();
  const auto cam = cp_test::linemod_camera();
  std::uniform_real_distribution<double> uw(0.2, 2.0);
  for (int N : {4, 5, 9, 32}) {
    for (int planar = 0; planar < 2; ++planar) {
      for (int s = 0; s < 10; ++s) {
        const cp_test::Scene sc = planar ? planar_scene(rng, N, cam) : cp_test::random_scene(rng, N, cam);
        const std::vector<Vec2> px = add_noise(rng, sc.keypoints, 1.0);
        std::vector<double> w(static_cast<std::size_t>(N));
        for (double& v : w) v = uw(rng);
        cp::EpnpInitializer init(cam, sc.points_obj);
        for (const double* weights : {static_cast<const double*>(nullptr), static_cast<const double*>(w.data())}) {
          cp::Pose<double> pose;
          const char* msg = "unset";
          const cp::PnpStatus st = init.initialize(px.data(), weights, px.size(), pose, msg);
          const cp::EpnpResult<double> ref = cp::epnp(cam, sc.points_obj.data(), px.data(), px.size(), weights);
          INFO("N = " << N << ", planar " << planar << ", weights " << (weights != nullptr));
          REQUIRE(st == ref.status);
          CHECK(std::string(msg) == ref.message);
          if (ref.ok()) {
            CHECK(cp_test::max_abs_diff(pose.R, ref.pose.R) == 0.0);
            CHECK(cp_test::max_abs_diff(pose.t, ref.pose.t) == 0.0);
          }
        }
      }
    }
  }
  // Statuses through the kept frame: collinear object points, too few positive weights, a NaN pixel.
  const cp_test::Scene sc = cp_test::random_scene(rng, 6, cam);
  std::vector<Vec3> line;
  for (int i = 0; i < 6; ++i) line.push_back(Vec3(0.01 * i, 0.02 * i, 0.5 + 0.01 * i));
  cp::EpnpInitializer collinear(cam, line);
  cp::Pose<double> pose;
  const char* msg = "";
  CHECK(collinear.initialize(sc.keypoints.data(), nullptr, 6, pose, msg) == cp::PnpStatus::DegenerateGeometry);
  CHECK(std::string(msg) == cp::epnp(cam, line, sc.keypoints).message);
  cp::EpnpInitializer init(cam, sc.points_obj);
  const std::vector<double> three = {1.0, 1.0, 1.0, 0.0, 0.0, 0.0};
  CHECK(init.initialize(sc.keypoints.data(), three.data(), 6, pose, msg) == cp::PnpStatus::TooFewPoints);
  CHECK(std::string(msg).find("positive weight") != std::string::npos);
  std::vector<Vec2> bad = sc.keypoints;
  bad[2](1) = std::numeric_limits<double>::quiet_NaN();
  CHECK(init.initialize(bad.data(), nullptr, 6, pose, msg) == cp::PnpStatus::NonFiniteInput);
  // Every weighted keypoint on one pixel gives no depth: refused, also when a keypoint of weight 0
  // lies elsewhere, and through the initializer's subset too (N > 64). Two pixels apart is a solve.
  std::vector<Vec2> one_pixel(6, sc.keypoints[0]);
  const cp::EpnpResult<double> same = cp::epnp(cam, sc.points_obj, one_pixel);
  CHECK(same.status == cp::PnpStatus::DegenerateGeometry);
  CHECK(std::string(same.message) == "all keypoints are on one pixel: no depth can be recovered");
  one_pixel[5] = sc.keypoints[5];
  const std::vector<double> zero_last = {1.0, 1.0, 1.0, 1.0, 1.0, 0.0};
  CHECK(init.initialize(one_pixel.data(), zero_last.data(), 6, pose, msg) == cp::PnpStatus::DegenerateGeometry);
  CHECK(std::string(msg) == same.message);
  CHECK(init.initialize(one_pixel.data(), nullptr, 6, pose, msg) != cp::PnpStatus::DegenerateGeometry);
  const cp_test::Scene dense = cp_test::random_scene(rng, 100, cam);
  cp::EpnpInitializer dense_init(cam, dense.points_obj);
  const std::vector<Vec2> dense_one(100, dense.keypoints[0]);
  CHECK(dense_init.initialize(dense_one.data(), nullptr, 100, pose, msg) == cp::PnpStatus::DegenerateGeometry);
  CHECK(std::string(msg) == same.message);
  // A frame of another point count is refused (the kept frame must be the object's).
  const auto frame = cp::detail::epnp_object_frame(sc.points_obj.data(), 5);
  CHECK_THROWS_WITH(cp::detail::epnp_in_frame(cam, frame, sc.points_obj.data(), sc.keypoints.data(), 6,
                                              static_cast<const double*>(nullptr), 6, cp::EpnpOptions<double>{}),
                    Catch::Contains("different number of points"));
}
