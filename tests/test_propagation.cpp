// Propagation and pose regions (propagation/): Sigma_y, the three region rules, volumes, membership.
#include <cmath>
#include <cstdio>
#include <limits>
#include <string>
#include <random>
#include <vector>

#include <Eigen/Eigenvalues>

#include "conformal_pose/propagation/pose_covariance.hpp"
#include "conformal_pose/propagation/pose_region.hpp"
#include "conformal_pose/rotation/euler_zyx.hpp"
#include "conformal_pose/visualization/instance_svg.hpp"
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

namespace {

// The outer ellipsoid of the family for weights p, written out: (sum p_n)(sum Q_n / p_n).
Eigen::Matrix3d outer_for_weights(const std::vector<Eigen::Matrix3d>& Q, const std::vector<double>& p) {
  double sum_p = 0.0;
  Eigen::Matrix3d S = Eigen::Matrix3d::Zero();
  for (std::size_t n = 0; n < Q.size(); ++n) {
    sum_p += p[n];
    S += Q[n] / p[n];
  }
  return sum_p * S;
}

// Brute force: the least det over the family by random multiplicative search on p (scale-free),
// from the min-trace weights, with a shrinking step. Independent of the library's fixed point.
double brute_force_min_det(const std::vector<Eigen::Matrix3d>& Q, std::mt19937_64& rng) {
  std::vector<double> p(Q.size());
  for (std::size_t n = 0; n < Q.size(); ++n) p[n] = std::sqrt(Q[n].trace());
  double best = outer_for_weights(Q, p).determinant();
  std::normal_distribution<double> g(0.0, 1.0);
  double step = 0.5;
  for (int it = 0; it < 6000; ++it) {
    std::vector<double> c = p;
    for (double& v : c) v *= std::exp(step * g(rng));
    const double d = outer_for_weights(Q, c).determinant();
    if (d < best) {
      best = d;
      p = c;
    }
    if (it % 500 == 499) step *= 0.5;
  }
  return best;
}

// The per-keypoint flat ellipsoids Q_n = J_bn S_n J_bn^T of one block (0: rotation, in the chart's
// degrees; 1: translation), from the region's public inputs: J in the tangent chart (radians),
// the chart Jacobian A (6x6, rotation rows already in degrees) and the keypoint shapes.
std::vector<Eigen::Matrix3d> flat_blocks(const Matrix6Xd& J_pose_keypoints, const Matrix6d& A, const KeypointRegions<double>& k,
                                         int block) {
  std::vector<Eigen::Matrix3d> Q;
  for (std::size_t n = 0; n < k.size(); ++n) {
    const Eigen::Matrix<double, 6, 2> Jn = A * J_pose_keypoints.middleCols<2>(2 * static_cast<Eigen::Index>(n));
    const Eigen::Matrix<double, 3, 2> Jb = Jn.middleRows<3>(3 * block);
    Q.push_back(Jb * k[n].shape() * Jb.transpose());
  }
  return Q;
}

}  // namespace

TEST_CASE("min-volume refinement shrinks the Linearized ellipsoid towards the family's least volume", "[propagation]") {
  auto rng = cp_test::rng_for_test();
  const double k = 180.0 / 3.14159265358979323846;
  const Matrix6d A = (Vector6d() << k, k, k, 1, 1, 1).finished().asDiagonal();
  PoseRegionOptions a, b;
  a.rule = b.rule = RegionRule::Linearized;
  a.linearized_min_volume = false;
  b.linearized_min_volume = true;
  // (1) A case where the trace choice is far from optimal: three segments along the axes of
  // lengths 10, 1, 1 (rank-1 Q_n). Min-trace weights (10, 1, 1) give diag(120, 12, 12)/(unit) with
  // det 17280; equal weights give diag(300, 3, 3), det 2700, the family's least (det is
  // (sum p)^3 prod(a_n^2 / p_n), least at equal p). Volumes scale with sqrt(det): ratio 2.53.
  {
    KeypointRegions<double> circles;
    for (int n = 0; n < 3; ++n) circles.push_back(KeypointRegion<double>::ellipse(Eigen::Vector2d(0, 0), Eigen::Matrix2d::Identity()));
    Matrix6Xd J = Matrix6Xd::Zero(6, 6);
    const double len[3] = {10.0, 1.0, 1.0};
    for (int n = 0; n < 3; ++n) {
      J(n, 2 * n) = 1e-3 * len[n];      // rotation (rad per px)
      J(3 + n, 2 * n) = 1e-4 * len[n];  // translation (m per px)
    }
    const auto ra = make_pose_region<Tangent>(Pose<double>{}, J, circles, a);
    const auto rb = make_pose_region<Tangent>(Pose<double>{}, J, circles, b);
    REQUIRE(ra.ok());
    REQUIRE(rb.ok());
    for (int block = 0; block < 2; ++block) {
      const Eigen::Matrix3d Sa = block == 0 ? ra.rotation.shape : ra.translation.shape;
      const Eigen::Matrix3d Sb = block == 0 ? rb.rotation.shape : rb.translation.shape;
      const auto Q = flat_blocks(J, A, circles, block);
      std::vector<double> trace_p, equal_p(3, 1.0);
      for (const auto& q : Q) trace_p.push_back(std::sqrt(q.trace()));
      const double det_trace = outer_for_weights(Q, trace_p).determinant();
      const double det_min = outer_for_weights(Q, equal_p).determinant();
      CAPTURE(block, Sa.determinant(), Sb.determinant(), det_trace, det_min);
      CHECK(Sa.determinant() == Approx(det_trace).epsilon(1e-9));  // without refinement: the trace choice
      CHECK(Sb.determinant() < 0.5 * Sa.determinant());            // the refinement matters here
      CHECK(Sb.determinant() <= det_min * (1.0 + 1e-3));            // and reaches the least det
      CHECK(Sb.determinant() >= det_min * (1.0 - 1e-9));            // which no outer ellipsoid beats
    }
  }
  // (2) Random cases: never larger than the trace choice, strictly smaller wherever the trace
  // choice is off by more than 1 % in det, and within 1e-3 of a brute-force least det.
  int off = 0;
  for (int it = 0; it < 30; ++it) {
    const auto regions = random_ellipses(rng, 9);
    const Matrix6Xd J = Matrix6Xd::Random(6, 18) * 1e-3;
    const auto ra = make_pose_region<Tangent>(Pose<double>{}, J, regions, a);
    const auto rb = make_pose_region<Tangent>(Pose<double>{}, J, regions, b);
    REQUIRE(ra.ok());
    REQUIRE(rb.ok());
    for (int block = 0; block < 2; ++block) {
      const double da = (block == 0 ? ra.rotation.shape : ra.translation.shape).determinant();
      const double db = (block == 0 ? rb.rotation.shape : rb.translation.shape).determinant();
      const double d_bf = brute_force_min_det(flat_blocks(J, A, regions, block), rng);
      CAPTURE(it, block, da, db, d_bf);
      CHECK(db <= da * (1 + 1e-12));
      CHECK(db <= d_bf * (1.0 + 1e-3));
      if (da > d_bf * 1.01) {
        ++off;
        CHECK(db < da * (1.0 - 1e-3));
      }
    }
  }
  CHECK(off >= 10);  // the random cases do exercise the refinement
}

TEMPLATE_TEST_CASE("Linearized contains the Minkowski sum: support functions, exactly, at random R", "[propagation]",
                   Tangent, EulerZYX) {
  // The Minkowski sum of the flat ellipsoids Q_n has support function sum_n sqrt(u^T Q_n u); the
  // ellipsoid {d^T Q^-1 d <= c} has sqrt(c u^T Q u). Containment holds iff the first is <= the
  // second in every direction u, so this is an exact test (no sampling of the inner set).
  using P = TestType;
  auto rng = cp_test::rng_for_test();
  std::normal_distribution<double> g(0.0, 1.0);
  const double k = 180.0 / 3.14159265358979323846;
  for (bool min_volume : {false, true}) {
    for (int N : {4, 9, 16}) {
      for (int rep = 0; rep < 4; ++rep) {
        Pose<double> pose;
        do pose.R = cp_test::random_rotation(rng);
        while (!(P::singularity_margin_deg(pose.R) > 15.0));
        pose.t = Eigen::Vector3d(0.1 * g(rng), 0.1 * g(rng), 1.0);
        const auto regions = random_ellipses(rng, N);
        const Matrix6Xd J = Matrix6Xd::Random(6, 2 * N) * 1e-3;
        PoseRegionOptions opt;
        opt.rule = RegionRule::Linearized;
        opt.linearized_min_volume = min_volume;
        const auto region = make_pose_region<P>(pose, J, regions, opt);
        REQUIRE(region.ok());
        Matrix6d A = Matrix6d::Identity();
        A.topLeftCorner<3, 3>() = k * P::J_param_tangent(pose.R);
        for (int block = 0; block < 2; ++block) {
          const auto Q = flat_blocks(J, A, regions, block);
          const Ellipsoid3& e = block == 0 ? region.rotation : region.translation;
          double worst = 0.0;
          for (int d = 0; d < 4000; ++d) {
            const Eigen::Vector3d u(g(rng), g(rng), g(rng));
            double h_sum = 0.0;
            for (const auto& q : Q) h_sum += std::sqrt(std::max(0.0, u.dot(q * u)));
            const double h = std::sqrt(e.scale * u.dot(e.shape * u));
            worst = std::max(worst, h_sum / h);
          }
          CAPTURE(P::name, min_volume, N, rep, block, worst);
          CHECK(worst <= 1.0 + 1e-9);
          // not vacuous: an outer ellipsoid of the family nearly touches the sum (Cauchy-Schwarz is
          // tight where p_n is proportional to sqrt(u^T Q_n u)); a Q twice too large gives 0.71.
          CHECK(worst > 0.8);
        }
      }
    }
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

TEST_CASE("misused region options throw before any early return, naming both values", "[propagation]") {
  auto rng = cp_test::rng_for_test();
  auto regions = random_ellipses(rng, 5);
  const Matrix6Xd J = Matrix6Xd::Random(6, 10);
  // With an unbounded keypoint region a valid rule gives Unbounded; a misused one is still misuse.
  auto unbounded = regions;
  unbounded[2] = KeypointRegion<double>::unbounded(Eigen::Vector2d(1, 1), RegionShape::Ellipse);
  const auto throws = [&](const PoseRegionOptions& o, const std::string& what) {
    CHECK_THROWS_WITH(check_pose_region_options(o), Catch::Contains(what));
    CHECK_THROWS_WITH(make_pose_region<Tangent>(Pose<double>{}, J, regions, o), Catch::Contains(what));
    CHECK_THROWS_WITH(make_pose_region<Tangent>(Pose<double>{}, J, unbounded, o), Catch::Contains(what));
  };
  PoseRegionOptions o;
  o.rule = RegionRule::PoseConformal;
  o.scales = {0.0, 9.0};
  throws(o, "pose-conformal scales must be positive (+inf allowed); got rotation 0, translation 9");
  o.scales = {9.0, std::numeric_limits<double>::quiet_NaN()};
  throws(o, "got rotation 9, translation nan");
  o.scales = {std::numeric_limits<double>::infinity(), 9.0};  // +inf is a valid (unbounded) scale
  CHECK_NOTHROW(check_pose_region_options(o));
  CHECK(make_pose_region<Tangent>(Pose<double>{}, J, regions, o).status == PoseRegionStatus::Unbounded);
  o.rule = RegionRule::Joint;
  o.joint_scale = {-1.0, 1.0, 1.0};
  throws(o, "joint scale must be positive (+inf allowed) (got -1)");
  o.joint_scale = {16.0, 1.0, std::numeric_limits<double>::infinity()};
  throws(o, "joint block weights must be positive and finite; got rotation 1, translation inf");
  o.rule = RegionRule::JointProduct;
  o.joint_product_scales = {7.0, -2.0};
  throws(o, "joint-product scales must be positive (+inf allowed); got rotation 7, translation -2");
  // Only the active rule's scales count: the bad joint-product ones do not matter to Unit.
  o.rule = RegionRule::Unit;
  CHECK_NOTHROW(check_pose_region_options(o));
  CHECK(make_pose_region<Tangent>(Pose<double>{}, J, unbounded, o).status == PoseRegionStatus::Unbounded);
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

TEST_CASE("pose-conformal coverage by simulation lies in the band from both sides", "[propagation][coverage]") {
  // Each repetition: a fresh calibration set of n instances and one fresh test instance, all
  // exchangeable: a random estimate, random keypoint regions and J, its Unit region's covariance
  // Sigma_b and a true pose at error d_b ~ N(0, m^2 Sigma_b) (m = 1.7, a miscalibrated covariance).
  // The scores d^T Sigma^-1 d are continuous, so each block's coverage is exactly
  // k/(n+1), k = ceil((n+1)(1-eps)): inside [1-eps, 1-eps+1/(n+1)). n = 50, eps = 0.1: k = 46,
  // coverage 0.902, band [0.9, 0.9196). An inflated scale (eps/2: k = 49, 0.961) lies above the
  // band's end plus noise, a deflated one (eps 0.2: k = 41, 0.804) below its start.
  auto rng = cp_test::rng_for_test();
  std::normal_distribution<double> g(0.0, 1.0);
  const double kDeg = 180.0 / 3.14159265358979323846, m = 1.7, eps = 0.1;
  const std::size_t n = 50;
  const int reps = 3000;
  Matrix6Xd last_J(6, 8);
  KeypointRegions<double> last_regions;
  auto draw = [&](PoseRegion<Tangent>& region, Pose<double>& truth) {
    Pose<double> hat;
    hat.R = cp_test::random_rotation(rng);
    hat.t = Eigen::Vector3d(0.1 * g(rng), 0.1 * g(rng), 1.0 + 0.1 * g(rng));
    last_regions = random_ellipses(rng, 4);
    for (Eigen::Index i = 0; i < last_J.size(); ++i) last_J.data()[i] = 1e-3 * g(rng);
    region = make_pose_region<Tangent>(hat, last_J, last_regions);
    REQUIRE(region.ok());
    const Eigen::Matrix3d LR = region.covariance.topLeftCorner<3, 3>().llt().matrixL();
    const Eigen::Matrix3d Lt = region.covariance.bottomRightCorner<3, 3>().llt().matrixL();
    const Eigen::Vector3d dR = m * LR * Eigen::Vector3d(g(rng), g(rng), g(rng));  // degrees
    const Eigen::Vector3d dt = m * Lt * Eigen::Vector3d(g(rng), g(rng), g(rng));
    truth.R = so3_exp(Eigen::Vector3d(dR / kDeg)) * hat.R;
    truth.t = hat.t + dt;
  };
  int covered_R = 0, covered_t = 0;
  std::vector<PoseCalibrationRecord> records(n);
  PoseRegion<Tangent> region;
  Pose<double> truth;
  for (int r = 0; r < reps; ++r) {
    for (std::size_t i = 0; i < n; ++i) {
      draw(region, truth);
      records[i] = make_pose_calibration_record(region, truth);
    }
    const PoseScaleCalibration c = calibrate_pose_scales(records, eps);
    REQUIRE(c.finite);
    draw(region, truth);
    // The test region: the library's PoseConformal rule on the test instance's own inputs.
    PoseRegionOptions o;
    o.rule = RegionRule::PoseConformal;
    o.scales = c.scales;
    const auto pc = make_pose_region<Tangent>(region.pose, last_J, last_regions, o);
    REQUIRE(pc.ok());
    covered_R += pc.contains_rotation(truth.R) ? 1 : 0;
    covered_t += pc.contains_translation(truth.t) ? 1 : 0;
  }
  // Two-sided false-alarm rate 1e-4 per check: z = 3.89 (normal approximation, reps p(1-p) > 500).
  const double z = 3.8906, lo = 1.0 - eps, hi = 1.0 - eps + 1.0 / (n + 1);
  const double sd_lo = std::sqrt(lo * (1 - lo) / reps), sd_hi = std::sqrt(hi * (1 - hi) / reps);
  // Power, stated and checked: the coverage under each mutant lies outside the band by more than
  // z of its own standard deviations (so a mutant passes with probability < 1e-4 too).
  const double inflated = 49.0 / 51.0, deflated = 41.0 / 51.0;
  REQUIRE(inflated - z * std::sqrt(inflated * (1 - inflated) / reps) > hi + z * sd_hi);
  REQUIRE(deflated + z * std::sqrt(deflated * (1 - deflated) / reps) < lo - z * sd_lo);
  for (const int covered : {covered_R, covered_t}) {
    const double p = double(covered) / reps;
    INFO("coverage " << p << " band [" << lo - z * sd_lo << ", " << hi + z * sd_hi << "]");
    CHECK(p >= lo - z * sd_lo);
    CHECK(p <= hi + z * sd_hi);
  }
}

TEST_CASE("is_positive_definite: the Cholesky shortcut agrees with the eigenvalue floor, condition 1 to 1e18",
          "[propagation]") {
  // Reference: Eigen's eigenvalues of the same matrix, judged by the definition (finite, largest
  // positive, smallest above rel_floor times the largest), for rotated spectra from well
  // conditioned to far below the floor, and indefinite ones.
  auto rng = cp_test::rng_for_test();
  std::uniform_real_distribution<double> u(-1.0, 1.0), expo(0.0, 18.0);
  int agree = 0, positive = 0, total = 0;
  for (int trial = 0; trial < 4000; ++trial) {
    const Eigen::Matrix3d Q = so3_exp(Eigen::Vector3d(3 * u(rng), 3 * u(rng), 3 * u(rng)));
    Eigen::Vector3d lambda(1.0, std::pow(10.0, -expo(rng) * 0.5), std::pow(10.0, -expo(rng)));
    if (trial % 10 == 0) lambda(2) = -lambda(2);           // indefinite
    if (trial % 37 == 0) lambda(2) = 0.0;                  // singular
    lambda *= std::pow(10.0, 40.0 * u(rng));               // any units
    const Eigen::Matrix3d m = Q * lambda.asDiagonal() * Q.transpose();
    const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(m, Eigen::EigenvaluesOnly);
    const double hi = es.eigenvalues().maxCoeff(), lo = es.eigenvalues().minCoeff();
    const bool expected = hi > 0.0 && lo > 1e-14 * hi;
    const bool got = is_positive_definite(m);
    // Well away from the floor the two must agree; within a factor 100 of it rounding may decide.
    const bool near_floor = std::abs(std::log10(std::abs(lo) / hi) + 14.0) < 2.0;
    if (!near_floor) {
      CAPTURE(trial, lambda.transpose(), lo, hi);
      CHECK(got == expected);
    }
    agree += got == expected;
    positive += expected;
    ++total;
  }
  CHECK(agree >= total - total / 20);
  CHECK(positive > total / 4);  // both outcomes are exercised
  CHECK(positive < total - total / 4);
  CHECK_FALSE(is_positive_definite(Eigen::Matrix3d(Eigen::Vector3d(1.0, 1.0, 1e-15).asDiagonal())));  // Cholesky succeeds, below the floor
  CHECK(is_positive_definite(Eigen::Matrix3d(Eigen::Vector3d(1.0, 1.0, 1e-13).asDiagonal())));
  CHECK_FALSE(is_positive_definite(Eigen::Matrix3d(Eigen::Matrix3d::Constant(std::numeric_limits<double>::quiet_NaN()))));
}

TEST_CASE("stored_pose_region answers membership as the region it was stored from", "[propagation]") {
  auto rng = cp_test::rng_for_test();
  std::normal_distribution<double> g(0.0, 1.0);
  const auto regions = random_ellipses(rng, 6);
  const Matrix6Xd J = Matrix6Xd::Random(6, 12) * 1e-3;
  Pose<double> p;
  p.R = euler_zyx_to_matrix(Eigen::Vector3d(10.0, -25.0, 60.0));
  p.t = Eigen::Vector3d(0.1, -0.05, 0.9);
  for (RegionRule rule : {RegionRule::Unit, RegionRule::Joint}) {
    PoseRegionOptions o;
    o.rule = rule;
    o.joint_scale = {9.0, 0.8, 1.3};
    const auto made = make_pose_region<Tangent>(p, J, regions, o);
    REQUIRE(made.ok());
    const auto stored = stored_pose_region<Tangent>(rule, made.pose, made.rotation, made.translation, made.joint);
    const Eigen::Matrix3d Lr = Eigen::Matrix3d(made.covariance.topLeftCorner<3, 3>()).llt().matrixL();
    const Eigen::Matrix3d Lt = Eigen::Matrix3d(made.covariance.bottomRightCorner<3, 3>()).llt().matrixL();
    int inside = 0;
    for (int i = 0; i < 400; ++i) {
      // poses around the estimate at 0.2 to 3 times the region's size
      const double s = 0.2 + 2.8 * (i % 20) / 19.0;
      const Eigen::Vector3d dr = s * (Lr * Eigen::Vector3d(g(rng), g(rng), g(rng)));
      const Eigen::Vector3d dt = s * (Lt * Eigen::Vector3d(g(rng), g(rng), g(rng)));
      const Pose<double> q{so3_exp(Eigen::Vector3d(dr * 3.14159265358979323846 / 180.0)) * p.R, p.t + dt};
      CHECK(stored.contains_rotation(q.R) == made.contains_rotation(q.R));
      CHECK(stored.contains_translation(q.t) == made.contains_translation(q.t));
      CHECK(stored.contains(q) == made.contains(q));
      inside += made.contains(q);
    }
    CHECK(inside > 20);   // the test sees both answers
    CHECK(inside < 380);
  }
}

TEST_CASE("instance_svg: boundary poses on the region's surface, one line per visible axis, labels escaped", "[propagation][svg]") {
  auto rng = cp_test::rng_for_test();
  const PinholeCamera<double> camera(572.4, 573.6, 325.3, 242.0);
  InstanceDrawing d;
  for (int n = 0; n < 6; ++n) d.keypoints_3d_m.push_back(Eigen::Vector3d::Random() * 0.05);
  d.regions = random_ellipses(rng, 6);
  for (const auto& r : d.regions) d.means_px.push_back(r.center());
  d.keypoints_gt_px = d.means_px;
  Pose<double> p;
  p.R = euler_zyx_to_matrix(Eigen::Vector3d(10.0, -25.0, 60.0));
  p.t = Eigen::Vector3d(0.01, -0.02, 0.8);
  d.pose_gt = p;
  d.estimate = p;
  const Matrix6Xd J = Matrix6Xd::Random(6, 12) * 1e-3;
  InstanceSvgOptions o;
  o.title = "duck <9> & \"friends\"";
  for (RegionRule rule : {RegionRule::Unit, RegionRule::Joint}) {
    PoseRegionOptions ro;
    ro.rule = rule;
    ro.joint_scale = {9.0, 0.8, 1.3};
    d.region = make_pose_region<Tangent>(p, J, d.regions, ro);
    REQUIRE(d.region.ok());
    const InstanceSvg pic = instance_svg(camera, d, o);
    const std::size_t poses = rule == RegionRule::Joint ? 12 + 24 : 12;
    CHECK(pic.boundary_poses == poses);
    // every pose drawn lies on the region's surface: Mahalanobis radius sqrt(scale)
    if (rule == RegionRule::Joint) {
      for (const auto& v : detail::ellipsoid_boundary(d.region.joint.shape, d.region.joint.scale, detail::boundary_directions(6, 24))) {
        const Pose<double> q = detail::tangent_offset_pose(p, v.head<3>(), v.tail<3>());
        CHECK(d.region.joint.mahalanobis_squared(d.region.pose_offset(q)) == Approx(d.region.joint.scale).epsilon(1e-9));
      }
    } else {
      for (const auto& v : detail::ellipsoid_boundary(d.region.rotation.shape, d.region.rotation.scale, detail::boundary_directions(3, 0)))
        CHECK(std::pow(d.region.rotation_radius(detail::tangent_offset_pose(p, v, Eigen::Vector3d::Zero()).R), 2) ==
              Approx(d.region.rotation.scale).epsilon(1e-9));
    }
    // three axes per boundary pose (all in front of the camera here), then the truth's and the estimate's
    const std::string boundary = pic.svg.substr(pic.svg.find("<g id=\"pose-region-boundary\">"),
                                                pic.svg.find("<g id=\"keypoint-regions\">") - pic.svg.find("<g id=\"pose-region-boundary\">"));
    CHECK(cp_test::count_occurrences(boundary, "<line ") == 3 * poses);
    CHECK(cp_test::count_occurrences(pic.svg, "<line ") == 3 * poses + 6);
    CHECK(cp_test::count_occurrences(pic.svg, "<ellipse ") == 6);
    CHECK(cp_test::count_occurrences(pic.svg, "<circle ") == 6);
    CHECK(pic.svg.find("duck &lt;9&gt; &amp; &quot;friends&quot;") != std::string::npos);
    CHECK(pic.svg.find("region&apos;s boundary") != std::string::npos);
    CHECK(pic.svg.find("<rect x=\"0\" y=\"0\" width=\"640\" height=\"480\" fill=\"#F4F4F4\"/>") != std::string::npos);
  }
  // the estimate's x axis: its first line, from the projected origin to the projected tip
  double extent = 0.0;
  for (const auto& x : d.keypoints_3d_m) extent = std::max(extent, x.norm());
  const Eigen::Vector2d o0 = camera(p.t), x0 = camera(Eigen::Vector3d(p.R * Eigen::Vector3d(0.6 * extent, 0, 0) + p.t));
  char want[160];
  std::snprintf(want, sizeof want, "<line x1=\"%.6g\" y1=\"%.6g\" x2=\"%.6g\" y2=\"%.6g\" stroke=\"#D62728\" stroke-width=\"3\"",
                o0(0), o0(1), x0(0), x0(1));
  CHECK(instance_svg(camera, d, o).svg.find(want) != std::string::npos);

  // an unbounded block has no boundary; no estimate: no region drawn, no estimate axes
  PoseRegionOptions inf;
  inf.rule = RegionRule::PoseConformal;
  inf.scales = {std::numeric_limits<double>::infinity(), 2.0};
  d.region = make_pose_region<Tangent>(p, J, d.regions, inf);
  CHECK(instance_svg(camera, d, o).boundary_poses == (d.region.ok() ? 6u : 0u));
  d.estimate.reset();
  CHECK(instance_svg(camera, d, o).boundary_poses == 0);
  CHECK(cp_test::count_occurrences(instance_svg(camera, d, o).svg, "<line ") == 3);
  // cropped: 640 wide, the view inside the image
  o.crop = true;
  o.width_px = 1280;
  CHECK(instance_svg(camera, d, o).svg.find("width=\"640\"") != std::string::npos);
  o.width_px = 0.0;
  CHECK_THROWS_WITH(instance_svg(camera, d, o), Catch::Contains("image size must be positive"));
}
