// Tests of pnp/p3p.hpp: Lambda Twist P3P against ground truth, an independent brute-force root
// count, OpenCV's P3P / AP3P, degenerate input and the float instantiation.
#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <vector>

#include <Eigen/Geometry>  // test_util.hpp uses Eigen::Quaterniond without including it
#include <catch2/catch.hpp>

#include "conformal_pose/pnp/p3p.hpp"
#include "test_util.hpp"

#ifdef CONFORMAL_POSE_HAVE_OPENCV
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>
#endif

namespace cp = conformal_pose;

namespace {

using Vec3 = Eigen::Vector3d;
using Vec2 = Eigen::Vector2d;

struct P3PInput {
  std::array<Vec3, 3> bearings;
  std::array<Vec3, 3> points;
  std::array<Vec2, 3> pixels;
  cp::Pose<double> gt;
};

P3PInput make_input(std::mt19937_64& rng, const cp::PinholeCamera<double>& cam) {
  const cp_test::Scene s = cp_test::random_scene(rng, 3, cam);
  P3PInput in;
  in.gt = s.pose;
  for (std::size_t i = 0; i < 3; ++i) {
    in.points[i] = s.points_obj[i];
    in.bearings[i] = s.pose.transform(s.points_obj[i]).normalized();
    in.pixels[i] = s.keypoints[i];
  }
  return in;
}

template <class Scalar>
double pose_distance(const cp::Pose<Scalar>& a, const cp::Pose<double>& b) {
  const cp::Pose<double> ad = a.template cast<double>();
  return std::max(cp::rotation_angle<double>(ad.R, b.R), (ad.t - b.t).norm());
}

template <class Scalar>
double best_distance(const std::array<cp::Pose<Scalar>, 4>& sols, int n, const cp::Pose<double>& gt) {
  double best = std::numeric_limits<double>::infinity();
  for (int k = 0; k < n; ++k) best = std::min(best, pose_distance(sols[static_cast<std::size_t>(k)], gt));
  return best;
}

// Independent root count: for a given l1 the (12) and (13) quadrics give l2 and l3 in closed form
// (two branches each); the (23) residual along l1 changes sign at every simple root. Roots are
// bracketed on a fine grid and bisected. Returns the depth triples with all depths positive.
std::vector<Vec3> brute_force_depths(const P3PInput& in) {
  const double a12 = (in.points[0] - in.points[1]).squaredNorm();
  const double a13 = (in.points[0] - in.points[2]).squaredNorm();
  const double a23 = (in.points[1] - in.points[2]).squaredNorm();
  const double b12 = in.bearings[0].dot(in.bearings[1]);
  const double b13 = in.bearings[0].dot(in.bearings[2]);
  const double b23 = in.bearings[1].dot(in.bearings[2]);
  // l2^2 - 2 b12 l1 l2 + l1^2 - a12 = 0 has real roots while l1^2 (1 - b12^2) <= a12.
  const double l1_max = std::min(std::sqrt(a12 / (1.0 - b12 * b12)), std::sqrt(a13 / (1.0 - b13 * b13)));
  std::vector<Vec3> out;
  for (int s2 = -1; s2 <= 1; s2 += 2) {
    for (int s3 = -1; s3 <= 1; s3 += 2) {
      auto depths = [&](double l1, Vec3& L) {
        const double q2 = a12 - l1 * l1 * (1.0 - b12 * b12), q3 = a13 - l1 * l1 * (1.0 - b13 * b13);
        if (q2 < 0.0 || q3 < 0.0) return false;
        L = Vec3(l1, b12 * l1 + s2 * std::sqrt(q2), b13 * l1 + s3 * std::sqrt(q3));
        return true;
      };
      auto f = [&](const Vec3& L) { return L(1) * L(1) + L(2) * L(2) - 2.0 * b23 * L(1) * L(2) - a23; };
      const int grid = 20000;
      Vec3 L_prev;
      bool have_prev = false;
      double f_prev = 0.0, l_prev = 0.0;
      for (int g = 1; g < grid; ++g) {
        const double l1 = l1_max * g / grid;
        Vec3 L;
        if (!depths(l1, L)) {
          have_prev = false;
          continue;
        }
        const double fl = f(L);
        if (have_prev && (fl > 0.0) != (f_prev > 0.0) && L.minCoeff() > 0.0 && L_prev.minCoeff() > 0.0) {
          double lo = l_prev, hi = l1, f_lo = f_prev;
          for (int it = 0; it < 200; ++it) {
            const double mid = 0.5 * (lo + hi);
            Vec3 Lm;
            depths(mid, Lm);
            const double fm = f(Lm);
            if ((fm > 0.0) == (f_lo > 0.0)) {
              lo = mid;
              f_lo = fm;
            } else {
              hi = mid;
            }
          }
          Vec3 Lr;
          depths(0.5 * (lo + hi), Lr);
          out.push_back(Lr);
        }
        L_prev = L;
        f_prev = fl;
        l_prev = l1;
        have_prev = true;
      }
    }
  }
  return out;
}

}  // namespace

TEST_CASE("p3p recovers the ground truth and every solution reprojects exactly", "[p3p]") {
  auto rng = cp_test::rng_for_test();
  const auto cam = cp_test::linemod_camera();
  const int scenes = 500;
  int total_solutions = 0;
  double worst_gt = 0.0, worst_reproj = 0.0, worst_orth = 0.0;
  for (int s = 0; s < scenes; ++s) {
    const P3PInput in = make_input(rng, cam);
    std::array<cp::Pose<double>, 4> sols;
    const int n = cp::solve_p3p(in.bearings, in.points, sols);
    REQUIRE(n >= 1);
    REQUIRE(n <= 4);
    total_solutions += n;
    worst_gt = std::max(worst_gt, best_distance(sols, n, in.gt));
    for (int k = 0; k < n; ++k) {
      const cp::Pose<double>& p = sols[static_cast<std::size_t>(k)];
      worst_orth = std::max(worst_orth, (p.R.transpose() * p.R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff());
      CHECK(p.R.determinant() == Approx(1.0).margin(1e-9));
      for (std::size_t i = 0; i < 3; ++i) {
        const Vec3 pc = p.transform(in.points[i]);
        REQUIRE(pc(2) > 0.0);
        worst_reproj = std::max(worst_reproj, (cam(pc) - in.pixels[i]).norm());
      }
    }
  }
  INFO("solutions per scene " << double(total_solutions) / scenes);
  CHECK(worst_gt < 1e-9);
  CHECK(worst_reproj < 1e-9);
  CHECK(worst_orth < 1e-9);
}

TEST_CASE("p3p pixel overload agrees with the bearing form", "[p3p]") {
  auto rng = cp_test::rng_for_test();
  const auto cam = cp_test::linemod_camera();
  for (int s = 0; s < 100; ++s) {
    const P3PInput in = make_input(rng, cam);
    std::array<cp::Pose<double>, 4> sols_b, sols_p;
    const int nb = cp::solve_p3p(in.bearings, in.points, sols_b);
    const int np = cp::solve_p3p(cam, in.pixels, in.points, sols_p);
    REQUIRE(nb == np);
    CHECK(best_distance(sols_p, np, in.gt) < 1e-9);
    for (int k = 0; k < np; ++k)
      CHECK(best_distance(sols_b, nb, sols_p[static_cast<std::size_t>(k)].cast<double>()) < 1e-9);
  }
}

TEST_CASE("p3p finds every real root with positive depths (brute-force count)", "[p3p]") {
  auto rng = cp_test::rng_for_test();
  const auto cam = cp_test::linemod_camera();
  int brute_roots = 0, multi = 0;
  for (int s = 0; s < 150; ++s) {
    // Wide-angle, near scenes have more multiple-solution configurations than the default.
    const cp_test::Scene sc = cp_test::random_scene(rng, 3, cam, s % 2 == 0 ? 0.1 : 0.4, s % 2 == 0 ? 1.0 : 0.6);
    P3PInput in;
    in.gt = sc.pose;
    for (std::size_t i = 0; i < 3; ++i) {
      in.points[i] = sc.points_obj[i];
      in.bearings[i] = sc.pose.transform(sc.points_obj[i]).normalized();
    }
    const std::vector<Vec3> roots = brute_force_depths(in);
    std::array<cp::Pose<double>, 4> sols;
    const int n = cp::solve_p3p(in.bearings, in.points, sols);
    brute_roots += static_cast<int>(roots.size());
    if (roots.size() > 1) ++multi;
    // Every bracketed root is one of ours (ours may also hold tangential double roots that a
    // sign-change scan cannot see, so the counts satisfy n >= roots).
    CHECK(n >= static_cast<int>(roots.size()));
    for (const Vec3& L : roots) {
      double best = std::numeric_limits<double>::infinity();
      for (int k = 0; k < n; ++k) {
        const cp::Pose<double>& p = sols[static_cast<std::size_t>(k)];
        const Vec3 Lk(p.transform(in.points[0]).norm(), p.transform(in.points[1]).norm(),
                      p.transform(in.points[2]).norm());
        best = std::min(best, (Lk - L).cwiseAbs().maxCoeff());
      }
      CHECK(best < 1e-7);
    }
  }
  INFO("bracketed roots " << brute_roots << ", scenes with several " << multi);
  CHECK(multi > 10);  // the check above must have seen multiple-solution scenes
}

#ifdef CONFORMAL_POSE_HAVE_OPENCV
TEST_CASE("p3p matches every valid OpenCV P3P and AP3P solution", "[p3p][opencv]") {
  auto rng = cp_test::rng_for_test();
  const auto cam = cp_test::linemod_camera();
  cv::Mat K(3, 3, CV_64F);
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) K.at<double>(r, c) = cam.K()(r, c);
  struct Tally {
    int returned = 0, accurate = 0, matched = 0;
  };
  Tally tally[2];
  for (int s = 0; s < 300; ++s) {
    const P3PInput in = make_input(rng, cam);
    std::array<cp::Pose<double>, 4> sols;
    const int n = cp::solve_p3p(cam, in.pixels, in.points, sols);
    std::vector<cv::Point3d> obj;
    std::vector<cv::Point2d> img;
    for (std::size_t i = 0; i < 3; ++i) {
      obj.emplace_back(in.points[i](0), in.points[i](1), in.points[i](2));
      img.emplace_back(in.pixels[i](0), in.pixels[i](1));
    }
    for (int m = 0; m < 2; ++m) {
      std::vector<cv::Mat> rvecs, tvecs;
      const int ncv = cv::solveP3P(obj, img, K, cv::Mat(), rvecs, tvecs, m == 0 ? cv::SOLVEPNP_P3P : cv::SOLVEPNP_AP3P);
      tally[m].returned += ncv;
      for (int k = 0; k < ncv; ++k) {
        cv::Mat Rcv;
        cv::Rodrigues(rvecs[static_cast<std::size_t>(k)], Rcv);
        cp::Pose<double> p;
        for (int r = 0; r < 3; ++r) {
          for (int c = 0; c < 3; ++c) p.R(r, c) = Rcv.at<double>(r, c);
          p.t(r) = tvecs[static_cast<std::size_t>(k)].at<double>(r);
        }
        // OpenCV's P3P (Gao) often returns poses that reproject to 1e-5..1e-3 px only; at this
        // conditioning (0.1 m object at 1 m) a pose moves by up to ~1.5 m or rad per px of
        // reprojection error (measured). So an OpenCV solution with error e must lie within
        // 10 e (+1e-9) of one of ours; behind-camera or grossly wrong poses are not solutions.
        double reproj = 0.0;
        bool in_front = true;
        for (std::size_t i = 0; i < 3; ++i) {
          const Vec3 pc = p.transform(in.points[i]);
          in_front = in_front && pc(2) > 0.0;
          reproj = std::max(reproj, (cam(pc) - in.pixels[i]).norm());
        }
        if (!in_front || reproj > 1e-3) continue;
        ++tally[m].accurate;
        if (best_distance(sols, n, p) < 10.0 * reproj + 1e-9) ++tally[m].matched;
      }
    }
  }
  for (int m = 0; m < 2; ++m) {
    INFO((m == 0 ? "P3P" : "AP3P") << ": returned " << tally[m].returned << ", valid " << tally[m].accurate
                                   << ", matched " << tally[m].matched);
    CHECK(tally[m].accurate > 200);  // the comparison must cover a good share of the scenes
    CHECK(tally[m].matched == tally[m].accurate);
  }
}
#endif

TEST_CASE("p3p returns 0 on degenerate input", "[p3p]") {
  auto rng = cp_test::rng_for_test();
  const auto cam = cp_test::linemod_camera();
  const P3PInput good = make_input(rng, cam);
  std::array<cp::Pose<double>, 4> sols;
  REQUIRE(cp::solve_p3p(good.bearings, good.points, sols) >= 1);  // the perturbations below matter

  P3PInput collinear = good;
  collinear.points[2] = good.points[0] + 0.7 * (good.points[1] - good.points[0]);
  CHECK(cp::solve_p3p(collinear.bearings, collinear.points, sols) == 0);

  P3PInput coincident = good;
  coincident.points[1] = good.points[0];
  CHECK(cp::solve_p3p(coincident.bearings, coincident.points, sols) == 0);

  P3PInput all_same = good;
  all_same.points[1] = all_same.points[2] = good.points[0];
  CHECK(cp::solve_p3p(all_same.bearings, all_same.points, sols) == 0);

  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();
  P3PInput nan_point = good;
  nan_point.points[1](2) = nan;
  CHECK(cp::solve_p3p(nan_point.bearings, nan_point.points, sols) == 0);
  P3PInput inf_ray = good;
  inf_ray.bearings[2](0) = inf;
  CHECK(cp::solve_p3p(inf_ray.bearings, inf_ray.points, sols) == 0);
  P3PInput zero_ray = good;
  zero_ray.bearings[0].setZero();
  CHECK(cp::solve_p3p(zero_ray.bearings, zero_ray.points, sols) == 0);
  P3PInput nan_pixel = good;
  nan_pixel.pixels[0](1) = nan;
  CHECK(cp::solve_p3p(cam, nan_pixel.pixels, nan_pixel.points, sols) == 0);
}

TEST_CASE("p3p bearings need not be unit length", "[p3p]") {
  auto rng = cp_test::rng_for_test();
  const auto cam = cp_test::linemod_camera();
  for (int s = 0; s < 50; ++s) {
    P3PInput in = make_input(rng, cam);
    for (std::size_t i = 0; i < 3; ++i) in.bearings[i] *= 0.3 + static_cast<double>(i);
    std::array<cp::Pose<double>, 4> sols;
    const int n = cp::solve_p3p(in.bearings, in.points, sols);
    CHECK(best_distance(sols, n, in.gt) < 1e-9);
  }
}

TEST_CASE("p3p float instantiation recovers the ground truth at float precision", "[p3p][float]") {
  auto rng = cp_test::rng_for_test();
  const auto cam = cp_test::linemod_camera();
  const int scenes = 300;
  std::vector<double> to_gt, to_double;
  for (int s = 0; s < scenes; ++s) {
    const P3PInput in = make_input(rng, cam);
    std::array<Eigen::Vector3f, 3> bf, pf;
    std::array<Vec3, 3> bd, pd;  // the float-rounded input, solved in double: the float answer's target
    for (std::size_t i = 0; i < 3; ++i) {
      bf[i] = in.bearings[i].cast<float>();
      pf[i] = in.points[i].cast<float>();
      bd[i] = bf[i].cast<double>();
      pd[i] = pf[i].cast<double>();
    }
    std::array<cp::Pose<float>, 4> sols;
    std::array<cp::Pose<double>, 4> ref;
    const int n = cp::solve_p3p(bf, pf, sols);
    const int nr = cp::solve_p3p(bd, pd, ref);
    REQUIRE(n >= 1);
    to_gt.push_back(best_distance(sols, n, in.gt));
    // The double solution of the rounded input nearest to the truth, and our float one nearest to it.
    int k_ref = 0;
    for (int k = 1; k < nr; ++k)
      if (pose_distance(ref[static_cast<std::size_t>(k)], in.gt) < pose_distance(ref[static_cast<std::size_t>(k_ref)], in.gt))
        k_ref = k;
    REQUIRE(nr >= 1);
    to_double.push_back(best_distance(sols, n, ref[static_cast<std::size_t>(k_ref)]));
  }
  std::sort(to_gt.begin(), to_gt.end());
  std::sort(to_double.begin(), to_double.end());
  auto q = [](const std::vector<double>& v, int pct) { return v[v.size() * static_cast<std::size_t>(pct) / 100]; };
  INFO("to ground truth: median " << q(to_gt, 50) << ", 95% " << q(to_gt, 95) << ", max " << to_gt.back());
  INFO("to double on the same input: median " << q(to_double, 50) << ", 95% " << q(to_double, 95) << ", max "
                                              << to_double.back());
  // float eps is 1.2e-7; this P3P amplifies input and arithmetic rounding by 1..100 (the
  // double runs above), so the float answer should sit within ~1e-5 typically, 1e-3 at worst.
  CHECK(q(to_gt, 50) < 1e-5);
  CHECK(to_gt.back() < 1e-3);
  CHECK(to_double.back() < 1e-3);
}

TEST_CASE("solve_p3p returns only rotations, even for extreme side ratios", "[p3p][fuzz]") {
  // Regression (fuzz_core_pose, tests/fuzz_corpus/fuzz_core_pose/regression_p3p_far_point_not_rotation):
  // two points 5 cm apart and one 10 m to 1e10 m away, arbitrary rays. The residual acceptance test
  // is relative to the longest side, so it used to admit depths that do not fit the short sides and
  // returned Y X^-1 with |R^T R - I| up to 1e5 (about half of all solutions here).
  auto rng = cp_test::rng_for_test();
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  int solutions = 0, not_rotation = 0;
  for (int trial = 0; trial < 3000; ++trial) {
    const std::array<Vec3, 3> X{Vec3(0.05 * u(rng), 0.05 * u(rng), 0.05 * u(rng)),
                                Vec3(0.05 * u(rng), 0.05 * u(rng), 0.05 * u(rng)),
                                Vec3(0.05 * u(rng), 0.05 * u(rng), std::pow(10.0, 1.0 + 9.0 * std::abs(u(rng))))};
    std::array<Vec3, 3> y;
    for (Vec3& r : y) r = Vec3(0.3 * u(rng), 0.3 * u(rng), 1.0).normalized();
    std::array<cp::Pose<double>, 4> sols;
    const int n = cp::solve_p3p(y, X, sols);
    for (int k = 0; k < n; ++k) {
      ++solutions;
      const double orth = (sols[k].R.transpose() * sols[k].R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff();
      if (!(orth < 1e-6 && sols[k].R.determinant() > 0.0)) ++not_rotation;
    }
  }
  CHECK(solutions > 100);  // the scenes do have solutions: the check below is not vacuous
  CHECK(not_rotation == 0);
}
