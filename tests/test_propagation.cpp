// Propagation and pose regions (propagation/): Sigma_y, the three region rules, volumes, membership.
#include <cmath>
#include <random>
#include <vector>

#include "conformal_pose/propagation/pose_covariance.hpp"
#include "conformal_pose/propagation/pose_region.hpp"
#include "conformal_pose/rotation/euler_zyx.hpp"
#include "test_util.hpp"

using namespace conformal_pose;

namespace {

KeypointRegions<double> random_ellipses(std::mt19937_64& rng, int N) {
  std::uniform_real_distribution<double> u(0.0, 1.0);
  KeypointRegions<double> k;
  for (int n = 0; n < N; ++n) {
    const double a = 1 + 9 * u(rng), b = 1 + 9 * u(rng), th = 3.14159 * u(rng);
    Eigen::Matrix2d V;
    V << std::cos(th), -std::sin(th), std::sin(th), std::cos(th);
    k.push_back(KeypointRegion<double>::ellipse(Eigen::Vector2d(100 * u(rng), 100 * u(rng)),
                                                V * Eigen::Vector2d(a * a, b * b).asDiagonal() * V.transpose()));
  }
  return k;
}

// A point of region n: centre + L u with |u| = radius_fraction (1: the boundary).
Eigen::Vector2d offset_in(const KeypointRegion<double>& k, std::mt19937_64& rng, double radius_fraction) {
  std::uniform_real_distribution<double> u(0.0, 6.283185307179586);
  const double th = u(rng);
  const Eigen::Matrix2d L = k.shape().llt().matrixL();
  return radius_fraction * (L * Eigen::Vector2d(std::cos(th), std::sin(th)));
}

}  // namespace

TEST_CASE("Sigma_y = sum_n J_n S_n J_n^T equals J blockdiag(S) J^T", "[propagation]") {
  auto rng = cp_test::rng_for_test();
  for (int N : {4, 9, 33}) {
    const auto regions = random_ellipses(rng, N);
    const Matrix6Xd J = Matrix6Xd::Random(6, 2 * N);
    Eigen::MatrixXd Sx = Eigen::MatrixXd::Zero(2 * N, 2 * N);
    for (int n = 0; n < N; ++n) Sx.block<2, 2>(2 * n, 2 * n) = regions[n].shape();
    const Eigen::MatrixXd ref = J * Sx * J.transpose();
    REQUIRE(cp_test::near(propagate_covariance(J, regions), ref, 1e-12));
  }
  REQUIRE_THROWS_AS(propagate_covariance(Matrix6Xd::Zero(6, 6), random_ellipses(rng, 2)), invalid_argument);
}

TEST_CASE("Linearized region contains J d for every d in the keypoint regions", "[propagation]") {
  auto rng = cp_test::rng_for_test();
  std::uniform_real_distribution<double> u(0.0, 1.0);
  for (bool min_volume : {false, true}) {
    for (int N : {4, 9, 16}) {
      const auto regions = random_ellipses(rng, N);
      Matrix6Xd J = Matrix6Xd::Random(6, 2 * N) * 1e-3;
      PoseRegionOptions opt;
      opt.rule = RegionRule::Linearized;
      opt.linearized_min_volume = min_volume;
      const auto region = make_pose_region<Tangent>(Pose<double>{}, J, regions, opt);
      REQUIRE(region.status == PoseRegionStatus::Success);
      // J here maps to the tangent chart in radians; the region is in degrees.
      const Matrix6Xd Jp = to_parameterization<Tangent>(J, Eigen::Matrix3d::Identity());
      double worst_R = 0, worst_t = 0;
      for (int draw = 0; draw < 10000; ++draw) {
        Eigen::VectorXd d(2 * N);
        const bool boundary = draw % 2 == 0;
        for (int n = 0; n < N; ++n) d.segment<2>(2 * n) = offset_in(regions[n], rng, boundary ? 1.0 : u(rng));
        const Eigen::Matrix<double, 6, 1> y = Jp * d;
        worst_R = std::max(worst_R, region.rotation.mahalanobis_squared(y.head<3>()));
        worst_t = std::max(worst_t, region.translation.mahalanobis_squared(y.tail<3>()));
      }
      INFO("N=" << N << " min_volume=" << min_volume << " worst " << worst_R << " " << worst_t);
      REQUIRE(worst_R <= 1.0 + 1e-9);
      REQUIRE(worst_t <= 1.0 + 1e-9);
      // not vacuous: the draws reach a good part of the ellipsoid (Minkowski sums are rounder)
      REQUIRE(worst_R > 0.2);
      REQUIRE(worst_t > 0.2);
    }
  }
}

TEST_CASE("min-volume refinement never grows the Linearized ellipsoid", "[propagation]") {
  auto rng = cp_test::rng_for_test();
  for (int it = 0; it < 50; ++it) {
    const auto regions = random_ellipses(rng, 9);
    const Matrix6Xd J = Matrix6Xd::Random(6, 18);
    PoseRegionOptions a, b;
    a.rule = b.rule = RegionRule::Linearized;
    a.linearized_min_volume = false;
    b.linearized_min_volume = true;
    const auto ra = make_pose_region<Tangent>(Pose<double>{}, J, regions, a);
    const auto rb = make_pose_region<Tangent>(Pose<double>{}, J, regions, b);
    REQUIRE(rb.rotation.volume() <= ra.rotation.volume() * (1 + 1e-12));
    REQUIRE(rb.translation.volume() <= ra.translation.volume() * (1 + 1e-12));
  }
}

TEST_CASE("volumes, scales and membership of an ellipsoid", "[propagation]") {
  Ellipsoid3 e;
  e.shape = Eigen::Vector3d(4.0, 9.0, 16.0).asDiagonal();
  e.scale = 2.25;  // Mahalanobis radius 1.5
  REQUIRE(e.volume() == Approx(4.0 / 3.0 * 3.14159265358979 * 2 * 3 * 4 * std::pow(1.5, 3)));
  REQUIRE(e.semi_axes().isApprox(Eigen::Vector3d(3.0, 4.5, 6.0)));
  REQUIRE(e.contains_offset(Eigen::Vector3d(2.99, 0, 0)));
  REQUIRE_FALSE(e.contains_offset(Eigen::Vector3d(3.01, 0, 0)));
  REQUIRE(e.contains_offset(Eigen::Vector3d(0, 0, 5.99)));
  REQUIRE_FALSE(e.contains_offset(Eigen::Vector3d(0, 0, 6.01)));
  e.scale = std::numeric_limits<double>::infinity();
  REQUIRE(e.contains_offset(Eigen::Vector3d(1e12, 0, 0)));
  REQUIRE(std::isinf(e.volume()));
}

TEST_CASE("ellipsoid volume stays exact when c^1.5 or det(Shape) leave the double range", "[propagation]") {
  const double k = 4.0 / 3.0 * 3.14159265358979323846;
  Ellipsoid3 e;
  // c^1.5 = 1e300, det = 1e-450 (underflows to 0 on its own): volume k 1e75.
  e.scale = 1e200;
  e.shape = Eigen::Matrix3d::Identity() * 1e-150;
  CHECK(e.volume() == Approx(k * 1e75).epsilon(1e-12));
  // c^1.5 = 1e-450 (underflows), det = 1e600 (overflows): volume k 1e-150.
  e.scale = 1e-300;
  e.shape = Eigen::Matrix3d::Identity() * 1e200;
  CHECK(e.volume() == Approx(k * 1e-150).epsilon(1e-12));
  // A volume beyond the double range is +inf, never NaN; a singular shape has volume 0.
  e.scale = 1e300;
  e.shape = Eigen::Matrix3d::Identity();
  CHECK(std::isinf(e.volume()));
  e.shape = Eigen::Vector3d(1.0, 1.0, 0.0).asDiagonal();
  CHECK(e.volume() == 0.0);
}

TEST_CASE("a pose-conformal scale whose region volume overflows is Unbounded, not Success", "[propagation]") {
  auto rng = cp_test::rng_for_test();
  const auto regions = random_ellipses(rng, 6);
  const Matrix6Xd J = Matrix6Xd::Random(6, 12) * 1e-3;
  PoseRegionOptions o;
  o.rule = RegionRule::PoseConformal;
  o.scales = {9.0, 9.0};
  const auto ok = make_pose_region<Tangent>(Pose<double>{}, J, regions, o);
  REQUIRE(ok.status == PoseRegionStatus::Success);
  REQUIRE(std::isfinite(ok.rotation.volume()));
  o.scales = {1e300, 9.0};  // (1e300)^1.5 overflows whatever the shape
  const auto big = make_pose_region<Tangent>(Pose<double>{}, J, regions, o);
  REQUIRE(big.status == PoseRegionStatus::Unbounded);
  CHECK_FALSE(big.message.empty());
  CHECK(std::isinf(big.rotation.volume()));
  CHECK(std::isinf(big.translation.volume()));
}

TEST_CASE("rotation coordinates: tangent covariance is (180/pi)^2 the radian one, Euler uses its Jacobian", "[propagation]") {
  auto rng = cp_test::rng_for_test();
  const auto regions = random_ellipses(rng, 6);
  const Matrix6Xd J = Matrix6Xd::Random(6, 12) * 1e-3;
  const Eigen::Matrix3d R = euler_zyx_to_matrix(Eigen::Vector3d(30.0, 20.0, -40.0));
  Pose<double> p;
  p.R = R;
  const auto rt = make_pose_region<Tangent>(p, J, regions);
  const Matrix6d S_rad = propagate_covariance(J, regions);
  const double k = 180.0 / 3.14159265358979323846;
  REQUIRE(cp_test::near(rt.covariance.topLeftCorner<3, 3>(), Eigen::Matrix3d(k * k * S_rad.topLeftCorner<3, 3>()), 1e-12));
  REQUIRE(cp_test::near(rt.covariance.bottomRightCorner<3, 3>(), Eigen::Matrix3d(S_rad.bottomRightCorner<3, 3>()), 1e-12));
  const auto re = make_pose_region<EulerZYX>(p, J, regions);
  const Eigen::Matrix3d P = EulerZYX::J_param_tangent(R);
  REQUIRE(cp_test::near(re.covariance.topLeftCorner<3, 3>(), Eigen::Matrix3d(P * rt.covariance.topLeftCorner<3, 3>() * P.transpose()), 1e-10));
  REQUIRE(re.rotation.center.isApprox(Eigen::Vector3d(30.0, 20.0, -40.0), 1e-12));
  // membership uses the same chart: a rotation along a principal axis at Mahalanobis radius 0.9 / 1.1
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(rt.rotation.shape);
  const Eigen::Vector3d axis = es.eigenvectors().col(0) * std::sqrt(es.eigenvalues()(0));  // degrees
  const Eigen::Matrix3d R_in = so3_exp(Eigen::Vector3d(0.9 * axis / k)) * R;
  const Eigen::Matrix3d R_out = so3_exp(Eigen::Vector3d(1.1 * axis / k)) * R;
  REQUIRE(rt.contains_rotation(R_in));
  REQUIRE_FALSE(rt.contains_rotation(R_out));
}

TEST_CASE("Euler chart: flagged near pitch 90, Singular at 90, tangent stays fine", "[propagation]") {
  auto rng = cp_test::rng_for_test();
  const auto regions = random_ellipses(rng, 6);
  const Matrix6Xd J = Matrix6Xd::Random(6, 12) * 1e-3;
  Pose<double> p;
  p.R = euler_zyx_to_matrix(Eigen::Vector3d(10.0, 87.0, 5.0));
  const auto near = make_pose_region<EulerZYX>(p, J, regions);
  REQUIRE(near.status == PoseRegionStatus::Success);
  REQUIRE(near.near_singularity);
  REQUIRE(near.singularity_margin_deg == Approx(3.0).margin(1e-9));
  p.R = euler_zyx_to_matrix(Eigen::Vector3d(10.0, 90.0, 5.0));
  const auto at = make_pose_region<EulerZYX>(p, J, regions);
  REQUIRE(at.status == PoseRegionStatus::Singular);
  REQUIRE_FALSE(at.ok());
  CHECK(std::isinf(at.rotation.volume()));  // no region: never the default unit ball's 4.19
  const auto tan = make_pose_region<Tangent>(p, J, regions);
  REQUIRE(tan.status == PoseRegionStatus::Success);
  REQUIRE_FALSE(tan.near_singularity);
  REQUIRE(detail::all_finite(tan.covariance));
}

TEST_CASE("unbounded keypoint regions give an unbounded pose region, never a number", "[propagation]") {
  auto rng = cp_test::rng_for_test();
  auto regions = random_ellipses(rng, 5);
  regions[2] = KeypointRegion<double>::unbounded(Eigen::Vector2d(1, 1), RegionShape::Ellipse);
  const auto r = make_pose_region<Tangent>(Pose<double>{}, Matrix6Xd::Random(6, 10), regions);
  REQUIRE(r.status == PoseRegionStatus::Unbounded);
  REQUIRE(r.contains(Pose<double>{Eigen::Matrix3d::Identity(), Eigen::Vector3d(1e9, 0, 0)}));
  REQUIRE(std::isinf(r.translation.volume()));
  // rank-deficient J: Degenerate, not a silent zero-volume success
  const auto d = make_pose_region<Tangent>(Pose<double>{}, Matrix6Xd::Zero(6, 8), random_ellipses(rng, 4));
  REQUIRE(d.status == PoseRegionStatus::Degenerate);
}

TEST_CASE("pose scales: exact conformal quantile of the Mahalanobis scores", "[propagation]") {
  auto rng = cp_test::rng_for_test();
  std::normal_distribution<double> g(0.0, 1.0);
  std::vector<PoseCalibrationRecord> rec;
  std::vector<double> sR, st;
  for (int i = 0; i < 99; ++i) {
    PoseCalibrationRecord r;
    r.valid = true;
    r.shape_rotation = Eigen::Vector3d(1 + i % 3, 2, 3).asDiagonal();
    r.shape_translation = Eigen::Vector3d(1e-4, 2e-4, 1e-3).asDiagonal();
    r.error_rotation = Eigen::Vector3d(g(rng), g(rng), g(rng));
    r.error_translation = Eigen::Vector3d(g(rng), g(rng), g(rng)) * 1e-2;
    sR.push_back(r.error_rotation.dot(r.shape_rotation.inverse() * r.error_rotation));
    st.push_back(r.error_translation.dot(r.shape_translation.inverse() * r.error_translation));
    rec.push_back(r);
  }
  rec[5].valid = false;  // scores +inf
  sR[5] = st[5] = std::numeric_limits<double>::infinity();
  const auto c = calibrate_pose_scales(rec, 0.1);
  std::sort(sR.begin(), sR.end());
  std::sort(st.begin(), st.end());
  REQUIRE(c.rotation.rank == 90);
  REQUIRE(c.scales.rotation == Approx(sR[89]).epsilon(1e-12));
  REQUIRE(c.scales.translation == Approx(st[89]).epsilon(1e-12));
  REQUIRE(c.invalid == 1);
  REQUIRE(c.finite);
  REQUIRE_FALSE(calibrate_pose_scales(std::vector<PoseCalibrationRecord>(rec.begin(), rec.begin() + 5), 0.1).finite);
  REQUIRE_THROWS_AS(calibrate_pose_scales({}, 0.1), invalid_argument);
}
