// Sampling baselines (baselines/): qhull hull volume and membership, RANSAG, Monte-Carlo propagation.
#include <algorithm>
#include <array>
#include <cmath>
#include <initializer_list>
#include <random>
#include <thread>
#include <vector>

#include <Eigen/Cholesky>
#include <Eigen/Geometry>  // test_util.hpp uses Eigen::Quaterniond
#include <catch2/catch.hpp>

#include "conformal_pose/baselines/convex_hull.hpp"
#include "conformal_pose/baselines/monte_carlo.hpp"
#include "conformal_pose/baselines/ransag.hpp"
#include "conformal_pose/pipeline/deterministic_region.hpp"
#include "conformal_pose/rotation/euler_zyx.hpp"
#include "test_util.hpp"

using namespace conformal_pose;

namespace {

constexpr double kRadToDeg = 57.29577951308232;

// ---------------------------------------------------------------------------------------------
// Independent hull: brute-force facet enumeration (points in general position). A triple (i,j,k)
// spans a facet iff every other point lies strictly on one side of its plane; the volume is the
// sum over facets of the tetrahedra (facet, interior point) (divergence theorem).
struct BruteHull {
  std::vector<Eigen::Vector4d> planes;  // outward (n, d), n.x + d <= 0 inside
  double volume = 0.0;
};

BruteHull brute_force_hull(const std::vector<Eigen::Vector3d>& p) {
  BruteHull h;
  Eigen::Vector3d c = Eigen::Vector3d::Zero();
  for (const auto& x : p) c += x;
  c /= static_cast<double>(p.size());
  const std::size_t n = p.size();
  for (std::size_t i = 0; i < n; ++i)
    for (std::size_t j = i + 1; j < n; ++j)
      for (std::size_t k = j + 1; k < n; ++k) {
        Eigen::Vector3d nrm = (p[j] - p[i]).cross(p[k] - p[i]);
        const double len = nrm.norm();
        if (!(len > 1e-12)) continue;
        nrm /= len;
        double d = -nrm.dot(p[i]);
        if (nrm.dot(c) + d > 0.0) {  // orient outward: the centroid is inside
          nrm = -nrm;
          d = -d;
        }
        bool facet = true;
        for (std::size_t m = 0; m < n && facet; ++m)
          if (m != i && m != j && m != k && nrm.dot(p[m]) + d > 0.0) facet = false;
        if (!facet) continue;
        h.planes.emplace_back(nrm(0), nrm(1), nrm(2), d);
        h.volume += std::abs((p[j] - p[i]).cross(p[k] - p[i]).dot(c - p[i])) / 6.0;
      }
  return h;
}

bool brute_contains(const BruteHull& h, const Eigen::Vector3d& x, double& margin) {
  double worst = -1e300;
  for (const auto& pl : h.planes) worst = std::max(worst, pl.head<3>().dot(x) + pl(3));
  margin = worst;
  return worst <= 0.0;
}

// ---------------------------------------------------------------------------------------------
// Scenes.
struct BallScene {
  PinholeCamera<double> cam = cp_test::linemod_camera();
  Pose<double> gt;
  std::vector<Eigen::Vector3d> points;
  std::vector<Eigen::Vector2d> exact;
  KeypointRegions<double> regions;
};

// N = 9 points of a 0.1 m cube at 1 m; balls of radius r around the exact projections, each
// centre offset by up to `offset_fraction` r so that the truth is not the centre.
BallScene ball_scene(std::mt19937_64& rng, double radius, double offset_fraction = 0.0) {
  BallScene s;
  const cp_test::Scene sc = cp_test::random_scene(rng, 9, s.cam);
  s.gt = sc.pose;
  s.points = sc.points_obj;
  s.exact = sc.keypoints;
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (const auto& x : s.exact) {
    const Eigen::Vector2d off(u(rng), u(rng));
    s.regions.push_back(KeypointRegion<double>::ball(x + offset_fraction * radius * off / std::sqrt(2.0), radius));
  }
  return s;
}

double rot_deg(const Eigen::Matrix3d& a, const Eigen::Matrix3d& b) { return rotation_angle(a, b) * kRadToDeg; }

}  // namespace

// =============================================================================================
// Convex hull
// =============================================================================================

TEST_CASE("hull: unit cube and tetrahedron volumes", "[baselines][hull]") {
  std::vector<Eigen::Vector3d> cube;
  for (int i = 0; i < 8; ++i) cube.emplace_back(i & 1, (i >> 1) & 1, (i >> 2) & 1);
  const ConvexHull3 h = convex_hull(cube);
  REQUIRE(h.ok());
  REQUIRE_FALSE(h.joggled);
  REQUIRE(h.volume.has_value());
  REQUIRE(*h.volume == Approx(1.0).epsilon(1e-12));
  REQUIRE(h.vertex_count == 8);
  REQUIRE(h.planes.size() == 12);  // 'Qt': six squares, two triangles each

  const std::vector<Eigen::Vector3d> tet{{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
  const ConvexHull3 t = convex_hull(tet);
  REQUIRE(t.ok());
  REQUIRE(*t.volume == Approx(1.0 / 6.0).epsilon(1e-12));
  REQUIRE(t.contains(Eigen::Vector3d(0.1, 0.1, 0.1)));
  REQUIRE_FALSE(t.contains(Eigen::Vector3d(0.4, 0.4, 0.4)));  // x + y + z = 1.2 > 1
  REQUIRE(t.contains(Eigen::Vector3d(1.0 / 3, 1.0 / 3, 1.0 / 3)));  // on the slanted face
  REQUIRE_FALSE(t.contains(Eigen::Vector3d(1.0 / 3, 1.0 / 3, 1.0 / 3 + 1e-6)));
  REQUIRE(t.max_plane_distance(Eigen::Vector3d(-1.0, 0.2, 0.2)) == Approx(1.0).epsilon(1e-12));
}

TEST_CASE("hull: affine image of a cube plus interior points has volume |det A|", "[baselines][hull]") {
  auto rng = cp_test::rng_for_test();
  std::uniform_real_distribution<double> u(0.0, 1.0), v(-1.0, 1.0);
  for (int rep = 0; rep < 5; ++rep) {
    Eigen::Matrix3d A;
    for (int i = 0; i < 9; ++i) A(i / 3, i % 3) = v(rng);
    A += 1.5 * Eigen::Matrix3d::Identity();  // keep it well conditioned
    const Eigen::Vector3d b(10 * v(rng), 10 * v(rng), 10 * v(rng));
    std::vector<Eigen::Vector3d> pts;
    for (int i = 0; i < 8; ++i) pts.push_back(A * Eigen::Vector3d(i & 1, (i >> 1) & 1, (i >> 2) & 1) + b);
    for (int i = 0; i < 200; ++i) pts.push_back(A * Eigen::Vector3d(u(rng), u(rng), u(rng)) + b);
    std::shuffle(pts.begin(), pts.end(), rng);
    const ConvexHull3 h = convex_hull(pts);
    REQUIRE(h.ok());
    REQUIRE(*h.volume == Approx(std::abs(A.determinant())).epsilon(1e-10));
    REQUIRE(h.vertex_count == 8);
    // Interior points inside, points beyond a face outside.
    REQUIRE(h.contains(A * Eigen::Vector3d(0.5, 0.5, 0.5) + b));
    REQUIRE_FALSE(h.contains(A * Eigen::Vector3d(0.5, 0.5, 1.01) + b));
  }
}

TEST_CASE("hull: random hull volume and membership against brute-force facet enumeration", "[baselines][hull]") {
  auto rng = cp_test::rng_for_test();
  std::normal_distribution<double> g(0.0, 1.0);
  std::uniform_real_distribution<double> u(-1.6, 1.6);
  for (int rep = 0; rep < 4; ++rep) {
    std::vector<Eigen::Vector3d> pts;
    for (int i = 0; i < 30; ++i) pts.emplace_back(g(rng), 0.5 * g(rng), 2.0 * g(rng));
    const BruteHull bh = brute_force_hull(pts);
    const ConvexHull3 h = convex_hull(pts);
    REQUIRE(h.ok());
    REQUIRE(bh.volume > 0.1);
    REQUIRE(*h.volume == Approx(bh.volume).epsilon(1e-10));
    REQUIRE(h.planes.size() == bh.planes.size());  // triangulated, general position
    int inside = 0, checked = 0;
    for (int q = 0; q < 2000; ++q) {
      const Eigen::Vector3d x(u(rng), 0.5 * u(rng), 2.0 * u(rng));
      double margin = 0.0;
      const bool in = brute_contains(bh, x, margin);
      if (std::abs(margin) < 1e-6) continue;  // too close to the boundary to call
      ++checked;
      inside += in;
      REQUIRE(h.contains(x) == in);
    }
    REQUIRE(checked > 1900);
    REQUIRE(inside > 100);             // both outcomes exercised
    REQUIRE(inside < checked - 100);
    for (const auto& p : pts) REQUIRE(h.contains(p));  // every input point is in its hull
  }
}

TEST_CASE("hull: coplanar and coincident points are joggled, volume ~0, no crash", "[baselines][hull]") {
  auto rng = cp_test::rng_for_test();
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const Eigen::Matrix3d Q = cp_test::random_rotation(rng);
  std::vector<Eigen::Vector3d> flat;
  for (int i = 0; i < 50; ++i) flat.push_back(Q * Eigen::Vector3d(u(rng), u(rng), 0.0) + Eigen::Vector3d(3, -2, 1));
  const ConvexHull3 h = convex_hull(flat);
  INFO(h.message);
  REQUIRE(h.ok());
  REQUIRE(h.joggled);
  REQUIRE(h.extent > 0.5);
  REQUIRE(*h.volume >= 0.0);
  REQUIRE(*h.volume < 1e-8 * h.extent * h.extent * h.extent);

  // A square's corners only (4 coplanar points), and all-identical points: never a crash; the
  // volume, if any, is ~0.
  const std::vector<Eigen::Vector3d> square{{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {1, 1, 0}};
  const ConvexHull3 s = convex_hull(square);
  REQUIRE(s.joggled);
  REQUIRE((!s.ok() || *s.volume < 1e-8));
  const std::vector<Eigen::Vector3d> same(12, Eigen::Vector3d(0.3, -0.2, 5.0));
  const ConvexHull3 z = convex_hull(same);
  REQUIRE((z.status == HullStatus::Degenerate || (z.ok() && *z.volume < 1e-12)));
  if (!z.ok()) REQUIRE_FALSE(z.volume.has_value());
}

TEST_CASE("hull: fewer than 4 points, non-finite input, threads", "[baselines][hull]") {
  std::vector<Eigen::Vector3d> three{{0, 0, 0}, {1, 0, 0}, {0, 1, 0}};
  const ConvexHull3 h = convex_hull(three);
  REQUIRE(h.status == HullStatus::TooFewPoints);
  REQUIRE_FALSE(h.volume.has_value());
  REQUIRE_FALSE(h.contains(Eigen::Vector3d(0.1, 0.1, 0.0)));
  REQUIRE(convex_hull(std::vector<Eigen::Vector3d>{}).status == HullStatus::TooFewPoints);
  three.push_back(Eigen::Vector3d(0, 0, std::nan("")));
  REQUIRE_THROWS_AS(convex_hull(three), conformal_pose::invalid_argument);

  // Thread-compatible: concurrent hulls (own qhT each) give the single-threaded answers.
  auto rng = cp_test::rng_for_test();
  std::normal_distribution<double> g(0.0, 1.0);
  std::vector<std::vector<Eigen::Vector3d>> sets(4);
  std::vector<double> expected;
  for (auto& s : sets) {
    for (int i = 0; i < 500; ++i) s.emplace_back(g(rng), g(rng), g(rng));
    expected.push_back(*convex_hull(s).volume);
  }
  std::vector<double> got(sets.size(), 0.0);
  std::vector<std::thread> threads;
  for (std::size_t k = 0; k < sets.size(); ++k)
    threads.emplace_back([&, k] {
      for (int rep = 0; rep < 10; ++rep) got[k] = *convex_hull(sets[k]).volume;
    });
  for (auto& t : threads) t.join();
  for (std::size_t k = 0; k < sets.size(); ++k) REQUIRE(got[k] == expected[k]);
}

// =============================================================================================
// RANSAG
// =============================================================================================

TEST_CASE("RANSAG: every kept sample has positive depths and reprojects into every region", "[baselines][ransag]") {
  auto rng = cp_test::rng_for_test();
  const BallScene s = ball_scene(rng, 4.0, 0.5);
  RansagOptions o;
  o.trials = 3000;
  o.seed = 17;
  const RansagResult r = ransag(s.cam, s.points, s.regions, o);
  REQUIRE(r.ok());
  REQUIRE(r.trials == 3000);
  REQUIRE(r.valid == r.samples.size());
  REQUIRE(r.valid > 50);
  REQUIRE(r.valid < r.p3p_solutions);  // the check rejects some solutions: it is not vacuous
  Eigen::Matrix3d R_sum = Eigen::Matrix3d::Zero();
  Eigen::Vector3d t_sum = Eigen::Vector3d::Zero();
  for (const Pose<double>& p : r.samples) {
    REQUIRE((p.R.transpose() * p.R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff() < 1e-9);
    REQUIRE(p.R.determinant() > 0.0);
    for (std::size_t n = 0; n < s.points.size(); ++n) {
      const Eigen::Vector3d pc = p.R * s.points[n] + p.t;
      REQUIRE(pc(2) > 0.0);
      // Independent check: the region's own Mahalanobis test, the camera functor's projection.
      REQUIRE(s.regions[n].mahalanobis_squared(s.cam(pc)) <= 1.0 + 1e-12);
    }
    R_sum += p.R;
    t_sum += p.t;
  }
  // Their average: mean t, SVD projection of the mean R.
  const double M = static_cast<double>(r.valid);
  REQUIRE(cp_test::max_abs_diff(r.average.t, t_sum / M) < 1e-12);
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(R_sum / M, Eigen::ComputeFullU | Eigen::ComputeFullV);
  REQUIRE(cp_test::max_abs_diff(r.average.R, Eigen::Matrix3d(svd.matrixU() * svd.matrixV().transpose())) < 1e-10);
  // The samples are spread (regions of 4 px), yet near the truth.
  REQUIRE(rot_deg(r.average.R, s.gt.R) < 2.0);
}

TEST_CASE("RANSAG: tiny regions around exact projections give samples at the ground truth", "[baselines][ransag]") {
  auto rng = cp_test::rng_for_test();
  const BallScene s = ball_scene(rng, 0.01);
  RansagOptions o;
  o.trials = 2000;
  o.seed = 3;
  const RansagResult r = ransag(s.cam, s.points, s.regions, o);
  REQUIRE(r.ok());
  REQUIRE(r.valid > 20);
  // 0.01 px over a ~100 px object is ~1e-4 rad and ~1e-4 relative depth: bounds at ~10x that.
  double worst_R = 0.0, worst_t = 0.0;
  for (const Pose<double>& p : r.samples) {
    worst_R = std::max(worst_R, rot_deg(p.R, s.gt.R));
    worst_t = std::max(worst_t, (p.t - s.gt.t).norm());
  }
  INFO("worst rotation " << worst_R << " deg, translation " << worst_t << " m");
  REQUIRE(worst_R < 0.05);
  REQUIRE(worst_t < 1e-3);
  // The average of samples all within that distance of the truth is closer still.
  REQUIRE(rot_deg(r.average.R, s.gt.R) < 0.01);
  REQUIRE((r.average.t - s.gt.t).norm() < 2e-4);
  // The hulls are tiny and within the samples' bounding boxes.
  const RansagRegion reg = ransag_region(r);
  REQUIRE(reg.ok());
  Eigen::Vector3d elo = Eigen::Vector3d::Constant(1e300), ehi = -elo, tlo = elo, thi = -elo;
  for (const Pose<double>& p : r.samples) {
    const Eigen::Vector3d e = reg.unwrapped_euler(p.R);
    elo = elo.cwiseMin(e);
    ehi = ehi.cwiseMax(e);
    tlo = tlo.cwiseMin(p.t);
    thi = thi.cwiseMax(p.t);
  }
  REQUIRE(*reg.rotation_volume_deg3() > 0.0);
  REQUIRE(*reg.rotation_volume_deg3() <= (ehi - elo).prod());
  REQUIRE(*reg.translation_volume_m3() > 0.0);
  REQUIRE(*reg.translation_volume_m3() <= (thi - tlo).prod());
  REQUIRE((ehi - elo).maxCoeff() < 0.2);  // degrees
}

TEST_CASE("RANSAG: seeded and reproducible", "[baselines][ransag]") {
  auto rng = cp_test::rng_for_test();
  const BallScene s = ball_scene(rng, 3.0, 0.5);
  RansagOptions o;
  o.trials = 800;
  o.seed = 42;
  const RansagResult a = ransag(s.cam, s.points, s.regions, o);
  const RansagResult b = ransag(s.cam, s.points, s.regions, o);
  REQUIRE(a.ok());
  REQUIRE(a.valid == b.valid);
  REQUIRE(a.average.R == b.average.R);  // bit-identical
  REQUIRE(a.average.t == b.average.t);
  o.seed = 43;
  const RansagResult c = ransag(s.cam, s.points, s.regions, o);
  REQUIRE(c.ok());
  REQUIRE((c.valid != a.valid || c.average.t != a.average.t));
  REQUIRE(c.average.t != a.average.t);
  // Not keeping the samples changes nothing else, and the region then refuses.
  o.seed = 42;
  o.keep_samples = false;
  const RansagResult d = ransag(s.cam, s.points, s.regions, o);
  REQUIRE(d.samples.empty());
  REQUIRE(d.valid == a.valid);
  REQUIRE(d.average.t == a.average.t);
  REQUIRE_THROWS_AS(ransag_region(d), conformal_pose::invalid_argument);
}

TEST_CASE("RANSAG: radius laws (binomial bounds) and ellipse mapping", "[baselines][ransag]") {
  std::mt19937_64 rng(cp_test::seed_from_test_name());
  const int n = 20000;
  // 5 sigma two-sided bounds: P(false failure) < 1e-6 per check.
  auto within = [&](int count, double p) { return std::abs(count - n * p) <= 5.0 * std::sqrt(n * p * (1 - p)); };
  Eigen::Matrix2d S;
  S << 30.0, 12.0, 12.0, 10.0;
  const std::array<KeypointRegion<double>, 2> regions{KeypointRegion<double>::ball(Eigen::Vector2d(100, 50), 5.0),
                                                      KeypointRegion<double>::ellipse(Eigen::Vector2d(-20, 7), S)};
  for (const auto& region : regions) {
    const RegionSampler sampler(region);
    int half_uniform = 0, half_area = 0, quadrant = 0;
    for (int i = 0; i < n; ++i) {
      const Eigen::Vector2d a = sampler.draw(rng, RadiusSampling::Uniform);
      const Eigen::Vector2d b = sampler.draw(rng, RadiusSampling::AreaUniform);
      REQUIRE(region.contains(a));
      REQUIRE(region.contains(b));
      half_uniform += region.mahalanobis_squared(a) <= 0.25;  // within r/2
      half_area += region.mahalanobis_squared(b) <= 0.25;
      // Direction uniform: in the whitened frame the first quadrant gets a quarter.
      const Eigen::Vector2d w = sampler.cholesky().triangularView<Eigen::Lower>().solve(Eigen::Vector2d(b - region.center()));
      quadrant += w(0) > 0.0 && w(1) > 0.0;
    }
    INFO("uniform " << half_uniform << " area " << half_area << " quadrant " << quadrant);
    REQUIRE(within(half_uniform, 0.5));
    REQUIRE(within(half_area, 0.25));
    REQUIRE(within(quadrant, 0.25));
  }
}

TEST_CASE("RANSAG region: Euler unwrapping makes the hull invariant to a yaw shift across 180", "[baselines][ransag]") {
  auto rng = cp_test::rng_for_test();
  const BallScene s = ball_scene(rng, 4.0, 0.5);
  RansagOptions o;
  o.trials = 3000;
  o.seed = 5;
  const RansagResult r = ransag(s.cam, s.points, s.regions, o);
  REQUIRE(r.valid >= 4);
  const RansagRegion base = ransag_region(r);
  REQUIRE(base.ok());
  REQUIRE(base.contains(r.average));
  REQUIRE(base.contains_rotation(r.samples.front().R));
  REQUIRE_FALSE(base.contains_translation(r.average.t + Eigen::Vector3d(0, 0, 0.5)));

  // Rz(a) R adds a to the yaw only (R = Rz(yaw) Ry Rx). Shift the cloud so its yaw straddles 180.
  const double yaw0 = base.euler_center_deg(0);
  const double a = 180.0 - yaw0;
  const Eigen::Matrix3d Rz = Eigen::AngleAxisd(a / kRadToDeg, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  RansagResult shifted = r;
  for (auto& p : shifted.samples) p.R = Rz * p.R;
  shifted.average.R = Rz * r.average.R;
  int above = 0;
  for (const auto& p : shifted.samples) above += matrix_to_euler_zyx(p.R)(0) > 0.0;
  REQUIRE(above > 0);  // the straddle really happens: raw yaws on both sides of +-180
  REQUIRE(above < static_cast<int>(shifted.samples.size()));
  const RansagRegion moved = ransag_region(shifted);
  REQUIRE(moved.ok());
  REQUIRE(*moved.rotation_volume_deg3() == Approx(*base.rotation_volume_deg3()).epsilon(1e-6));
  REQUIRE(*moved.translation_volume_m3() == *base.translation_volume_m3());
  REQUIRE(moved.contains_rotation(shifted.samples.back().R));
  REQUIRE(moved.contains_rotation(shifted.average.R));
}

TEST_CASE("RANSAG: too few samples and bad input", "[baselines][ransag]") {
  auto rng = cp_test::rng_for_test();
  BallScene s = ball_scene(rng, 3.0);
  // Regions far from any consistent pose: no valid sample.
  KeypointRegions<double> bad = s.regions;
  bad[0] = KeypointRegion<double>::ball(s.exact[0] + Eigen::Vector2d(200, 0), 1.0);
  RansagOptions o;
  o.trials = 200;
  const RansagResult r = ransag(s.cam, s.points, bad, o);
  REQUIRE(r.status == RansagStatus::NoValidSample);
  REQUIRE(r.valid == 0);
  const RansagRegion reg = ransag_region(r);
  REQUIRE_FALSE(reg.ok());
  REQUIRE_FALSE(reg.rotation_volume_deg3().has_value());
  REQUIRE_FALSE(reg.translation_volume_m3().has_value());
  // 1..3 samples: hull status TooFewPoints, no volume.
  RansagResult few;
  few.status = RansagStatus::Success;
  few.valid = 3;
  few.samples.assign(3, s.gt);
  few.average = s.gt;
  REQUIRE(ransag_region(few).rotation_hull.status == HullStatus::TooFewPoints);
  REQUIRE_FALSE(ransag_region(few).translation_volume_m3().has_value());

  REQUIRE(ransag(s.cam, {s.points[0], s.points[1]}, {s.regions[0], s.regions[1]}).status == RansagStatus::TooFewPoints);
  REQUIRE_THROWS_AS(ransag(s.cam, s.points, KeypointRegions<double>(s.regions.begin(), s.regions.begin() + 5)),
                    conformal_pose::invalid_argument);
  KeypointRegions<double> unb = s.regions;
  unb[2] = KeypointRegion<double>::unbounded(s.exact[2], RegionShape::Ball);
  REQUIRE_THROWS_AS(ransag(s.cam, s.points, unb), conformal_pose::invalid_argument);
  o.trials = 0;
  REQUIRE_THROWS_AS(ransag(s.cam, s.points, s.regions, o), conformal_pose::invalid_argument);
}

// =============================================================================================
// Monte-Carlo propagation
// =============================================================================================

namespace {

// Relative Frobenius difference per block (rotation deg^2, translation m^2), the larger of the two:
// the 6x6 mixes units, so each block is compared on its own scale.
double block_rel(const Matrix6d& A, const Matrix6d& B) {
  const double r = (A - B).topLeftCorner<3, 3>().norm() / B.topLeftCorner<3, 3>().norm();
  const double t = (A - B).bottomRightCorner<3, 3>().norm() / B.bottomRightCorner<3, 3>().norm();
  return std::max(r, t);
}

struct McLevel {
  double rel_mc_ift = 0, rel_lin_ift = 0, rel_mc_lin = 0, rel_euler = 0;
  std::size_t failed = 0;
};

// Keypoint Gaussians with covariance s^2 C_n around noisy means (the nominal then has non-zero
// residuals, as a real estimate does); the IFT sees the same Sigma_n as region shapes and
// W_n = Sigma_n^-1; both use the quadratic loss (see monte_carlo.hpp on Huber). The same seed at
// every level: the standard-normal draws z are common, only scaled, so the sampling error of the
// linear part is the same at both levels and the change is the nonlinearity's.
McLevel mc_level(double s, std::size_t draws) {
  std::mt19937_64 rng(20250101);  // the geometry is fixed across levels
  const PinholeCamera<double> cam = cp_test::linemod_camera();
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::normal_distribution<double> g(0.0, 1.0);
  Pose<double> gt;
  gt.R = euler_zyx_to_matrix(Eigen::Vector3d(30.0, 20.0, -40.0));
  gt.t = Eigen::Vector3d(0.05, -0.03, 1.0);
  std::vector<Eigen::Vector3d> P;
  KeypointPrediction<double> G;
  KeypointRegions<double> K;
  Eigen::VectorXd x0(18);
  for (int n = 0; n < 9; ++n) {
    P.emplace_back(0.02 * u(rng), 0.02 * u(rng), 0.02 * u(rng));  // a 4 cm object: a duck at 1 m
    Eigen::Matrix2d A;
    A << 1 + 0.5 * u(rng), 0.3 * u(rng), 0.3 * u(rng), 1 + 0.5 * u(rng);
    const Eigen::Matrix2d C = s * s * (A * A.transpose());
    const Eigen::Matrix2d L = C.llt().matrixL();
    const Eigen::Vector2d mean = cam(Eigen::Vector3d(gt.R * P.back() + gt.t)) + L * Eigen::Vector2d(g(rng), g(rng));
    G.emplace_back(mean, C);
    K.push_back(KeypointRegion<double>::ellipse(mean, C));
    x0.segment<2>(2 * n) = mean;
  }
  DeterministicPoseRegion<Tangent, QuadraticLoss> det(cam, P);
  const auto& r = det.estimate(G, K);
  REQUIRE(r.ok());
  DeterministicPoseRegion<EulerZYX, QuadraticLoss> det_e(cam, P);
  const auto& re = det_e.estimate(G, K);
  REQUIRE(re.ok());

  MonteCarloOptions o;
  o.draws = draws;
  o.seed = 99;
  o.keep_samples = true;
  const MonteCarloResult mc = monte_carlo_pose(cam, P, G, r.pose(), o, QuadraticLoss{});
  REQUIRE(mc.ok());
  REQUIRE(mc.samples.size() + mc.failed == draws);
  REQUIRE(mc.keypoint_draws.cols() == static_cast<Eigen::Index>(mc.samples.size()));

  // The same draws through the IFT's linear map: sample covariance of J dx (degrees, metres).
  Matrix6d A = Matrix6d::Identity();
  A.topLeftCorner<3, 3>() *= kRadToDeg;
  const Eigen::MatrixXd Y = (A * r.ift.J_pose_keypoints) * (mc.keypoint_draws.colwise() - x0);
  const Eigen::MatrixXd Yc = Y.colwise() - Y.rowwise().mean();
  const Matrix6d C_lin = Yc * Yc.transpose() / static_cast<double>(Y.cols() - 1);

  McLevel out;
  out.failed = mc.failed;
  out.rel_mc_ift = block_rel(mc.tangent.covariance, r.region.covariance);
  out.rel_lin_ift = block_rel(C_lin, r.region.covariance);
  out.rel_mc_lin = block_rel(mc.tangent.covariance, C_lin);
  out.rel_euler = block_rel(mc.euler_zyx.covariance, re.region.covariance);
  // The ellipsoids carry the same numbers as the covariance, PoseRegion's Ellipsoid3 form.
  REQUIRE(mc.tangent.rotation.scale == 1.0);
  REQUIRE(mc.tangent.rotation.shape == Eigen::Matrix3d(mc.tangent.covariance.topLeftCorner<3, 3>()));
  REQUIRE(mc.euler_zyx.translation.center == Eigen::Vector3d(mc.euler_zyx.mean.tail<3>()));
  return out;
}

}  // namespace

TEST_CASE("Monte-Carlo: sample covariance converges to the IFT Sigma_y as the noise shrinks", "[baselines][monte-carlo]") {
  const std::size_t M = 1500;
  // Relative Frobenius sampling error of a 3x3 covariance block: about 1.5 sqrt(2/M) (0.055 here);
  // the bound is 4 sqrt(2/M).
  const double sampling_bound = 4.0 * std::sqrt(2.0 / static_cast<double>(M));
  const McLevel hi = mc_level(6.0, M);
  const McLevel mid = mc_level(3.0, M);
  const McLevel lo = mc_level(1.0, M);
  INFO("s=6: MC-IFT " << hi.rel_mc_ift << " lin-IFT " << hi.rel_lin_ift << " MC-lin " << hi.rel_mc_lin << " euler "
                      << hi.rel_euler);
  INFO("s=3: MC-IFT " << mid.rel_mc_ift << " lin-IFT " << mid.rel_lin_ift << " MC-lin " << mid.rel_mc_lin << " euler "
                      << mid.rel_euler);
  INFO("s=1: MC-IFT " << lo.rel_mc_ift << " lin-IFT " << lo.rel_lin_ift << " MC-lin " << lo.rel_mc_lin << " euler "
                      << lo.rel_euler);
  REQUIRE(hi.failed == 0);
  REQUIRE(mid.failed == 0);
  REQUIRE(lo.failed == 0);
  // The same z at every level gives nearly the same sampling error (J changes only through the
  // nominal's residuals).
  for (const McLevel* l : {&hi, &mid, &lo}) REQUIRE(l->rel_lin_ift < sampling_bound);
  // Premise of the design: at the higher noise the nonlinearity is well above sampling error ...
  REQUIRE(hi.rel_mc_lin > 3.0 * hi.rel_lin_ift);
  // ... so the MC-vs-IFT difference must fall when the noise is halved, and the sampling-free
  // nonlinear gap must fall at least linearly (theory: O(s^2) for Gaussian x, a factor ~4).
  REQUIRE(mid.rel_mc_ift < 0.6 * hi.rel_mc_ift);
  REQUIRE(mid.rel_mc_lin < 0.5 * hi.rel_mc_lin);
  REQUIRE(lo.rel_mc_lin < 0.5 * mid.rel_mc_lin);
  // At 1 px the nonlinearity is a few percent at most: MC and IFT agree to sampling error plus
  // that, in the tangent chart and in Euler ZYX alike.
  REQUIRE(lo.rel_mc_lin < 0.05);
  REQUIRE(lo.rel_mc_ift < lo.rel_lin_ift + 0.05);
  REQUIRE(lo.rel_euler < lo.rel_lin_ift + 0.05);
  REQUIRE(lo.rel_euler < mid.rel_euler);
}

TEST_CASE("Monte-Carlo: seeded, failures counted, balls read as Sigma = r^2 I", "[baselines][monte-carlo]") {
  auto rng = cp_test::rng_for_test();
  const BallScene s = ball_scene(rng, 2.0, 0.5);
  DeterministicPoseRegion<Tangent, HuberLoss> det(s.cam, s.points);
  const auto& r = det.estimate(s.regions);
  REQUIRE(r.ok());
  MonteCarloOptions o;
  o.draws = 100;
  o.seed = 8;
  const MonteCarloResult a = monte_carlo_pose(s.cam, s.points, s.regions, r.pose(), o);
  const MonteCarloResult b = monte_carlo_pose(s.cam, s.points, s.regions, r.pose(), o);
  REQUIRE(a.ok());
  REQUIRE(a.failed == 0);
  REQUIRE(a.draws == 100);
  REQUIRE(a.tangent.covariance == b.tangent.covariance);
  o.seed = 9;
  const MonteCarloResult c = monte_carlo_pose(s.cam, s.points, s.regions, r.pose(), o);
  REQUIRE(c.tangent.covariance != a.tangent.covariance);
  // Balls as Gaussians N(c, r^2 I): identical to passing those Gaussians explicitly.
  KeypointPrediction<double> G;
  for (const auto& k : s.regions) G.push_back(KeypointGaussian<double>::isotropic(k.center(), 2.0));
  o.seed = 8;
  const MonteCarloResult d = monte_carlo_pose(s.cam, s.points, G, r.pose(), o);
  REQUIRE(cp_test::max_abs_diff(d.tangent.covariance, a.tangent.covariance) < 1e-12);
  // The Euler chart's rotation centre sits at the nominal's angles (mean offset small vs spread).
  const Eigen::Vector3d e_hat = matrix_to_euler_zyx(r.pose().R);
  const Eigen::Vector3d spread = a.euler_zyx.covariance.diagonal().head<3>().cwiseSqrt();
  REQUIRE(((a.euler_zyx.mean.head<3>() - e_hat).array().abs() < spread.array()).all());

  // A re-solve that cannot succeed is counted, not averaged: an iteration budget of 0 fails all.
  o.refine.max_iterations = 0;
  const MonteCarloResult f = monte_carlo_pose(s.cam, s.points, s.regions, r.pose(), o);
  REQUIRE(f.failed == 100);
  REQUIRE(f.status == MonteCarloStatus::TooFewSamples);
  o.draws = 1;
  REQUIRE_THROWS_AS(monte_carlo_pose(s.cam, s.points, s.regions, r.pose(), o), conformal_pose::invalid_argument);
}
