// Tests for pnp/refine.hpp: Levenberg-Marquardt on the PnP objective, fast and generic paths.
#include <cmath>
#include <limits>
#include <random>
#include <vector>

#include <Eigen/Core>

#include "conformal_pose/ift/ift.hpp"
#include "conformal_pose/rotation/tangent_chart.hpp"
#include "conformal_pose/pnp/refine.hpp"
#include "test_util.hpp"

#ifdef CONFORMAL_POSE_HAVE_OPENCV
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>
#endif

namespace cp = conformal_pose;

namespace {

template <class Loss>
using Term = cp::ReprojectionTerm<cp::PinholeCamera<double>, Loss>;

template <class Loss>
std::vector<Term<Loss>> terms_for(const cp_test::Scene& s, const Loss& loss, const Eigen::Matrix2d& W) {
  std::vector<Term<Loss>> terms;
  for (const auto& z : s.points_obj) {
    Term<Loss> t;
    t.z = z;
    t.W = W;
    t.camera = cp_test::linemod_camera();
    t.loss = loss;
    terms.push_back(t);
  }
  return terms;
}

cp::Pose<double> perturbed(const cp::Pose<double>& p, std::mt19937_64& rng, double rot_rad, double trans_m) {
  std::normal_distribution<double> n01(0.0, 1.0);
  cp::Vector6d dy;
  for (int i = 0; i < 6; ++i) dy(i) = n01(rng);
  dy.head<3>() *= rot_rad / dy.head<3>().norm();
  dy.tail<3>() *= trans_m / dy.tail<3>().norm();
  return cp::tangent_retract(p, dy);
}

std::vector<Eigen::Vector2d> noisy(const std::vector<Eigen::Vector2d>& x, std::mt19937_64& rng, double sigma) {
  std::normal_distribution<double> n01(0.0, 1.0);
  std::vector<Eigen::Vector2d> out;
  for (const auto& k : x) out.push_back(k + sigma * Eigen::Vector2d(n01(rng), n01(rng)));
  return out;
}

}  // namespace

TEMPLATE_TEST_CASE("refine_pose recovers a zero-noise pose from a perturbed start", "[refine]", cp::QuadraticLoss,
                   cp::HuberLoss, cp::CauchyLoss) {
  auto rng = cp_test::rng_for_test();
  const auto cam = cp_test::linemod_camera();
  for (int N : {4, 6, 9, 32}) {
    CAPTURE(N);
    const auto scene = cp_test::random_scene(rng, N, cam);
    const auto terms = terms_for(scene, TestType{}, Eigen::Matrix2d::Identity() / 4.0);
    const auto start = perturbed(scene.pose, rng, 0.08, 0.03);  // ~4.6 deg, 3 cm
    const auto res = cp::refine_pose(terms, scene.keypoints, start);
    INFO(res.message);
    REQUIRE(res.status == cp::PnpStatus::Success);
    CHECK(res.message.empty());
    CHECK(cp::rotation_angle(res.pose.R, scene.pose.R) < 1e-9);
    CHECK((res.pose.t - scene.pose.t).norm() < 1e-9);
    CHECK(res.cost < 1e-15);
    // Floor: rounding of r (~1e-13 px) times |d2O/dy dx| (~1e2 per point here), well below the
    // IFT's default max_gradient_norm of 1e-6.
    CHECK(res.gradient_norm < 1e-8);
    CHECK(res.iterations > 0);
    CHECK(res.iterations < 30);
  }
}

TEMPLATE_TEST_CASE("generic (autodiff Newton-LM) path equals the fast path on noisy scenes", "[refine]",
                   cp::QuadraticLoss, cp::HuberLoss, cp::CauchyLoss) {
  auto rng = cp_test::rng_for_test();
  const auto cam = cp_test::linemod_camera();
  Eigen::Matrix2d W;
  W << 0.30, 0.05, 0.05, 0.20;
  for (int N : {5, 12}) {
    const auto scene = cp_test::random_scene(rng, N, cam);
    const auto x = noisy(scene.keypoints, rng, 2.0);
    const auto terms = terms_for(scene, TestType{}, W);
    const auto start = perturbed(scene.pose, rng, 0.03, 0.01);
    const auto fast = cp::refine_pose(terms, x, start);
    const auto gen = cp::refine_pose_generic(terms, x, start);
    REQUIRE(fast.ok());
    REQUIRE(gen.ok());
    CHECK(cp::rotation_angle(fast.pose.R, gen.pose.R) < 1e-10);
    CHECK((fast.pose.t - gen.pose.t).norm() < 1e-10);
    CHECK(std::abs(fast.cost - gen.cost) <= 1e-12 * fast.cost);
    CHECK(fast.cost > 1e-3);  // noisy: a real non-zero residual minimum
    // The reported gradient norm is the IFT's, at the same pose.
    const auto ift = cp::ift_jacobian_fast(terms, x, fast.pose);
    CHECK(std::abs(ift.gradient_norm - fast.gradient_norm) <= 1e-9 + 1e-6 * fast.gradient_norm);
  }
}

TEST_CASE("refined pose is a stationary point: every small chart step raises the cost", "[refine]") {
  auto rng = cp_test::rng_for_test();
  const auto cam = cp_test::linemod_camera();
  const auto scene = cp_test::random_scene(rng, 9, cam);
  const auto x = noisy(scene.keypoints, rng, 1.5);
  const auto terms = terms_for(scene, cp::HuberLoss(1.345), Eigen::Matrix2d::Identity() / 2.25);
  const auto res = cp::refine_pose(terms, x, scene.pose);
  REQUIRE(res.ok());
  auto cost = [&](const cp::Pose<double>& p) {
    double c = 0.0;
    for (std::size_t n = 0; n < terms.size(); ++n) c += terms[n](p.R, p.t, x[n]);
    return c;
  };
  CHECK(std::abs(cost(res.pose) - res.cost) <= 1e-12 * res.cost);
  for (int i = 0; i < 6; ++i)
    for (double sgn : {-1.0, 1.0}) {
      cp::Vector6d dy = cp::Vector6d::Zero();
      dy(i) = sgn * 1e-5;
      CHECK(cost(cp::tangent_retract(res.pose, dy)) > res.cost);
    }
}

#ifdef CONFORMAL_POSE_HAVE_OPENCV
TEST_CASE("agrees with OpenCV solvePnP (SQPNP + ITERATIVE refinement) on unweighted least squares", "[refine][opencv]") {
  auto rng = cp_test::rng_for_test();
  const auto cam = cp_test::linemod_camera();
  cv::Mat K = (cv::Mat_<double>(3, 3) << cam.fx(), 0.0, cam.cx(), 0.0, cam.fy(), cam.cy(), 0.0, 0.0, 1.0);
  int compared = 0;
  for (int rep = 0; rep < 12; ++rep) {
    const int N = 6 + rep;
    const auto scene = cp_test::random_scene(rng, N, cam);
    const auto x = noisy(scene.keypoints, rng, 1.0);
    std::vector<cv::Point3d> obj;
    std::vector<cv::Point2d> img;
    for (int n = 0; n < N; ++n) {
      obj.emplace_back(scene.points_obj[n](0), scene.points_obj[n](1), scene.points_obj[n](2));
      img.emplace_back(x[n](0), x[n](1));
    }
    cv::Mat rvec, tvec;
    REQUIRE(cv::solvePnP(obj, img, K, cv::noArray(), rvec, tvec, false, cv::SOLVEPNP_SQPNP));
    REQUIRE(cv::solvePnP(obj, img, K, cv::noArray(), rvec, tvec, true, cv::SOLVEPNP_ITERATIVE));
    cv::Mat Rcv;
    cv::Rodrigues(rvec, Rcv);
    cp::Pose<double> ocv;
    for (int i = 0; i < 3; ++i) {
      for (int j = 0; j < 3; ++j) ocv.R(i, j) = Rcv.at<double>(i, j);
      ocv.t(i) = tvec.at<double>(i);
    }
    // Same objective: sum |r|^2 (QuadraticLoss = s/2, W = I), started from OpenCV's own start.
    cv::Mat rvec0, tvec0;
    cv::solvePnP(obj, img, K, cv::noArray(), rvec0, tvec0, false, cv::SOLVEPNP_SQPNP);
    cv::Rodrigues(rvec0, Rcv);
    cp::Pose<double> start;
    for (int i = 0; i < 3; ++i) {
      for (int j = 0; j < 3; ++j) start.R(i, j) = Rcv.at<double>(i, j);
      start.t(i) = tvec0.at<double>(i);
    }
    start.R = cp::project_to_so3(start.R);
    const auto terms = terms_for(scene, cp::QuadraticLoss{}, Eigen::Matrix2d::Identity());
    const auto res = cp::refine_pose(terms, x, start);
    REQUIRE(res.ok());
    CAPTURE(N, cp::rotation_angle(res.pose.R, ocv.R), (res.pose.t - ocv.t).norm());
    CHECK(cp::rotation_angle(res.pose.R, ocv.R) < 1e-6);
    CHECK((res.pose.t - ocv.t).norm() < 1e-6);
    ++compared;
  }
  CHECK(compared == 12);
}
#endif

TEST_CASE("refine_pose statuses: NaN, too few points, behind the camera, iteration limit", "[refine]") {
  auto rng = cp_test::rng_for_test();
  const auto cam = cp_test::linemod_camera();
  const auto scene = cp_test::random_scene(rng, 8, cam);
  const auto x = noisy(scene.keypoints, rng, 1.0);
  const auto terms = terms_for(scene, cp::HuberLoss(1.345), Eigen::Matrix2d::Identity());
  const auto start = perturbed(scene.pose, rng, 0.1, 0.05);

  auto bad_x = x;
  bad_x[2](0) = std::numeric_limits<double>::quiet_NaN();
  CHECK(cp::refine_pose(terms, bad_x, start).status == cp::PnpStatus::NonFiniteInput);
  CHECK(cp::refine_pose_generic(terms, bad_x, start).status == cp::PnpStatus::NonFiniteInput);
  auto bad_terms = terms;
  bad_terms[1].W(0, 1) = std::numeric_limits<double>::infinity();
  CHECK(cp::refine_pose(bad_terms, x, start).status == cp::PnpStatus::NonFiniteInput);
  auto bad_start = start;
  bad_start.t(1) = std::numeric_limits<double>::quiet_NaN();
  CHECK(cp::refine_pose(terms, x, bad_start).status == cp::PnpStatus::NonFiniteInput);

  const std::vector<Term<cp::HuberLoss>> two(terms.begin(), terms.begin() + 2);
  const std::vector<Eigen::Vector2d> two_x(x.begin(), x.begin() + 2);
  const auto few = cp::refine_pose(two, two_x, start);
  CHECK(few.status == cp::PnpStatus::TooFewPoints);
  CHECK(few.message.find('2') != std::string::npos);
  CHECK(cp::refine_pose_generic(two, two_x, start).status == cp::PnpStatus::TooFewPoints);

  cp::Pose<double> behind = scene.pose;
  behind.t = -scene.pose.t;
  CHECK(cp::refine_pose(terms, x, behind).status == cp::PnpStatus::PointBehindCamera);

  // A point at depth 1e-300 with X/Z and Y/Z of order 1: the cost is finite but d2/dt2 ~ (fx/Z)^2
  // overflows. That is NonFiniteInput, never Success, and never blamed on a point behind the camera.
  {
    std::vector<Term<cp::HuberLoss>> tiny_terms = terms;
    std::vector<Eigen::Vector2d> tiny_x = x;
    cp::Pose<double> at_origin;  // R = I, t = 0: camera frame = object frame
    for (std::size_t i = 0; i < tiny_terms.size(); ++i) {
      tiny_terms[i].z = scene.pose.transform(scene.points_obj[i]);
      tiny_x[i] = cam(tiny_terms[i].z) + Eigen::Vector2d(0.5, -0.5);
    }
    tiny_terms[3].z = Eigen::Vector3d(1e-300, 2e-300, 1e-300);
    const auto r = cp::refine_pose(tiny_terms, tiny_x, at_origin);
    CHECK(r.status == cp::PnpStatus::NonFiniteInput);
    CHECK(r.message.find("behind") == std::string::npos);
    CHECK_FALSE(r.ok());
    const auto g = cp::refine_pose_generic(tiny_terms, tiny_x, at_origin);
    CHECK_FALSE(g.ok());
  }

  cp::RefineOptions one;
  one.max_iterations = 1;
  const auto lim = cp::refine_pose(terms, x, start, one);
  CHECK(lim.status == cp::PnpStatus::NoConvergence);
  CHECK(lim.iterations == 1);
  CHECK(lim.message.find("max_iterations") != std::string::npos);
  CHECK(std::isfinite(lim.gradient_norm));
  CHECK(lim.gradient_norm > 1e-6);

  CHECK_THROWS_AS(cp::refine_pose(terms, std::vector<Eigen::Vector2d>(3), start), cp::invalid_argument);
  cp::Pose<double> not_rot = start;
  not_rot.R *= 1.1;
  CHECK_THROWS_AS(cp::refine_pose(terms, x, not_rot), cp::invalid_argument);
}

TEST_CASE("refine_pose converges from a large perturbation on a well-spread scene", "[refine]") {
  auto rng = cp_test::rng_for_test();
  const auto cam = cp_test::linemod_camera();
  int ok = 0;
  for (int rep = 0; rep < 20; ++rep) {
    const auto scene = cp_test::random_scene(rng, 12, cam);
    const auto x = noisy(scene.keypoints, rng, 1.0);
    const auto terms = terms_for(scene, cp::HuberLoss(1.345), Eigen::Matrix2d::Identity());
    const auto res = cp::refine_pose(terms, x, perturbed(scene.pose, rng, 0.35, 0.1));  // 20 deg, 10 cm
    if (res.ok() && cp::rotation_angle(res.pose.R, scene.pose.R) < 0.05) ++ok;
  }
  CHECK(ok >= 18);
}

namespace {
/// `last` is a double, exact linearization holding H_yx, the same to the bit as a fresh one at `pose`.
void check_last_is_fresh(const cp::PinholeObjective<cp::HuberLoss>& objective, const cp::Pose<double>& pose,
                         const cp::Linearization& last) {
  REQUIRE(last.ok());
  REQUIRE(last.exact());
  REQUIRE(last.with_H_yx);
  CHECK_FALSE(last.single_precision);
  CHECK_FALSE(last.single_precision_hessian);
  cp::Linearization fresh;
  fresh.with_H_yx = true;
  REQUIRE(objective.linearize(pose, cp::HessianKind::Exact, fresh));
  CHECK(last.cost == fresh.cost);
  CHECK(cp_test::max_abs_diff(last.gradient, fresh.gradient) == 0.0);
  CHECK(cp_test::max_abs_diff(last.H_yy, fresh.H_yy) == 0.0);
  CHECK(cp_test::max_abs_diff(last.H_yx, fresh.H_yx) == 0.0);
}
}  // namespace

TEST_CASE("refine_pose leaves the linearization at the returned pose in workspace.last, whatever the step count",
          "[refine]") {
  // The LM swaps its two linearizations by pointer on each accepted step and moves the last one into
  // workspace.last once at the end: after an odd or an even number of steps, last must be the
  // linearization at the returned pose, identical to a fresh one there.
  auto rng = cp_test::rng_for_test();
  const auto cam = cp_test::linemod_camera();
  bool odd = false, even = false;
  cp::RefineWorkspace ws;
  ws.with_H_yx = true;
  for (int rep = 0; rep < 12; ++rep) {
    const auto scene = cp_test::random_scene(rng, 10 + rep, cam);
    const auto x = noisy(scene.keypoints, rng, 1.0);
    cp::PinholeObjective<cp::HuberLoss> objective(cam, scene.points_obj, cp::HuberLoss(1.345));
    for (std::size_t n = 0; n < x.size(); ++n) objective.observe(n, x[n], Eigen::Matrix2d::Identity());
    const auto res = cp::refine_pose(objective, perturbed(scene.pose, rng, 0.02 * (1 + rep % 4), 0.01), {}, ws);
    REQUIRE(res.ok());
    (res.iterations % 2 ? odd : even) = true;
    check_last_is_fresh(objective, res.pose, ws.last);
    CHECK(ws.last.cost == res.cost);
    CHECK(ws.last.gradient.norm() == res.gradient_norm);
  }
  CHECK(odd);
  CHECK(even);
}

namespace {
/// Counts the linearizations the refiner makes, by precision, and remembers the last pose.
struct PrecisionCounter {
  const cp::PinholeObjective<cp::HuberLoss>* inner;
  mutable int single = 0, dbl = 0, single_near = 0, mixed = 0;
  static constexpr bool has_gauss_newton = true;
  std::size_t size() const { return inner->size(); }
  bool linearize(const cp::Pose<double>& p, cp::HessianKind k, cp::Linearization& out) const {
    const bool ok = inner->linearize(p, k, out);
    (out.single_precision ? single : out.single_precision_hessian ? mixed : dbl)++;
    // A single-precision gradient this close to the minimum is not fit for a step (refine.hpp).
    if (ok && out.single_precision && out.gradient.norm() <= 1e-5 * out.gradient_scale) ++single_near;
    return ok;
  }
};
}  // namespace

TEST_CASE("single-precision steps far from the minimum: the same minimum, a double linearization handed back",
          "[refine]") {
  auto rng = cp_test::rng_for_test();
  const auto cam = cp_test::linemod_camera();
  int saved = 0, mixed = 0;
  for (int rep = 0; rep < 8; ++rep) {
    const int N = rep % 2 ? 300 : 64;
    const auto scene = cp_test::random_scene(rng, N, cam);
    const auto x = noisy(scene.keypoints, rng, 2.0);
    cp::PinholeObjective<cp::HuberLoss> objective(cam, scene.points_obj, cp::HuberLoss(1.345));
    for (std::size_t n = 0; n < x.size(); ++n) objective.observe(n, x[n], Eigen::Matrix2d::Identity() / 4.0);
    const auto start = perturbed(scene.pose, rng, 0.05, 0.02);
    CAPTURE(rep, N);
    PrecisionCounter with{&objective}, without{&objective};
    cp::RefineOptions double_only;
    double_only.single_precision_steps = false;
    cp::RefineWorkspace ws, ws_double;
    ws.with_H_yx = ws_double.with_H_yx = true;
    const auto a = cp::refine_pose(with, start, {}, ws);
    const auto b = cp::refine_pose(without, start, double_only, ws_double);
    REQUIRE(a.ok());
    REQUIRE(b.ok());
    CHECK(with.single >= 1);
    CHECK(with.single_near == 0);
    CHECK(without.single == 0);
    CHECK(without.mixed == 0);
    // Both stop where the double gradient test holds: the same minimum to far below 1e-9.
    CHECK(cp::rotation_angle(a.pose.R, b.pose.R) <= 1e-11);
    CHECK((a.pose.t - b.pose.t).norm() <= 1e-11 * b.pose.t.norm());
    CHECK(std::abs(a.cost - b.cost) <= 1e-12 * b.cost);
    // No more steps than double-only refinement, and fewer double passes (those with a double
    // gradient and a single-precision H_yy counted apart).
    CHECK(with.single + with.mixed + with.dbl <= without.dbl + 1);
    CHECK(with.dbl <= 2);
    saved += without.dbl - with.dbl;
    mixed += with.mixed;
    // The linearization handed back is double, exact, with H_yx, at the returned pose.
    check_last_is_fresh(objective, a.pose, ws.last);
  }
  CHECK(saved >= 8);
  CHECK(mixed >= 8);  // the step before last, at least, from a double gradient and a float H_yy

  // Stopped by max_iterations after one single-precision step: still a double linearization, at the
  // returned pose, and NoConvergence with a finite gradient norm.
  const auto scene = cp_test::random_scene(rng, 128, cam);
  const auto x = noisy(scene.keypoints, rng, 2.0);
  cp::PinholeObjective<cp::HuberLoss> objective(cam, scene.points_obj, cp::HuberLoss(1.345));
  for (std::size_t n = 0; n < x.size(); ++n) objective.observe(n, x[n], Eigen::Matrix2d::Identity() / 4.0);
  PrecisionCounter counter{&objective};
  cp::RefineOptions one;
  one.max_iterations = 1;
  cp::RefineWorkspace ws;
  const auto lim = cp::refine_pose(counter, perturbed(scene.pose, rng, 0.2, 0.05), one, ws);
  CHECK(lim.status == cp::PnpStatus::NoConvergence);
  CHECK(counter.single >= 1);
  REQUIRE(ws.last.ok());
  CHECK_FALSE(ws.last.single_precision);
  CHECK_FALSE(ws.last.allow_single_precision);
  cp::Linearization fresh;
  REQUIRE(objective.linearize(lim.pose, ws.last.kind, fresh));
  CHECK(ws.last.gradient == fresh.gradient);
  CHECK(lim.gradient_norm == fresh.gradient.norm());

  // Zero noise, started at the truth: the single-precision first linearization is too close to the
  // minimum for a step, is redone in double, and the refinement succeeds with no step at all.
  cp::PinholeObjective<cp::HuberLoss> exact_obj(cam, scene.points_obj, cp::HuberLoss(1.345));
  for (std::size_t n = 0; n < x.size(); ++n) exact_obj.observe(n, scene.keypoints[n], Eigen::Matrix2d::Identity());
  PrecisionCounter at_truth{&exact_obj};
  const auto z = cp::refine_pose(at_truth, scene.pose);
  CHECK(z.ok());
  CHECK(z.iterations == 0);
  CHECK(at_truth.single == 1);
  CHECK(at_truth.dbl == 1);
}

namespace {
/// Records, per linearization the refiner makes, whether it was asked to hold H_yx.
struct HyxCounter {
  const cp::PinholeObjective<cp::HuberLoss>* inner;
  mutable int with = 0, total = 0;
  static constexpr bool has_gauss_newton = true;
  std::size_t size() const { return inner->size(); }
  bool linearize(const cp::Pose<double>& p, cp::HessianKind k, cp::Linearization& out) const {
    const bool ok = inner->linearize(p, k, out);
    ++total;
    with += out.with_H_yx;
    return ok;
  }
};
}  // namespace

TEST_CASE("H_yx only in linearizations that may be the last, and always in the last exact one", "[refine]") {
  // The LM asks for H_yx only after a step from a gradient small enough to reach the test
  // (refine.hpp, kMayBeLast); whenever it stops on an exact linearization without it, that one is
  // made again with H_yx. Checked on converged refinements (one or two passes with H_yx, not
  // every exact one) and on ones cut short by max_iterations (where the last exact linearization
  // was not expected to be the last).
  auto rng = cp_test::rng_for_test();
  const auto cam = cp_test::linemod_camera();
  int converged = 0, cut = 0, exact_passes = 0, hyx_passes = 0;
  for (int rep = 0; rep < 12; ++rep) {
    const int N = rep % 3 == 0 ? 16 : rep % 3 == 1 ? 64 : 300;
    const auto scene = cp_test::random_scene(rng, N, cam);
    const auto x = noisy(scene.keypoints, rng, 2.0);
    cp::PinholeObjective<cp::HuberLoss> objective(cam, scene.points_obj, cp::HuberLoss(1.345));
    for (std::size_t n = 0; n < x.size(); ++n) objective.observe(n, x[n], Eigen::Matrix2d::Identity() / 4.0);
    const auto start = perturbed(scene.pose, rng, 0.05, 0.02);
    for (int max_it : {1, 2, 3, 4, 50}) {
      CAPTURE(rep, N, max_it);
      cp::RefineOptions opt;
      opt.max_iterations = max_it;
      HyxCounter counter{&objective};
      cp::RefineWorkspace ws;
      ws.with_H_yx = true;
      const auto res = cp::refine_pose(counter, start, opt, ws);
      REQUIRE(ws.last.ok());
      if (res.ok()) {
        ++converged;
        REQUIRE(ws.last.exact());
        CHECK(counter.with <= 2);
      } else {
        CHECK(res.status == cp::PnpStatus::NoConvergence);
      }
      if (!ws.last.exact()) continue;
      if (!res.ok()) ++cut;
      // The last exact linearization holds H_yx, the same to the bit as a fresh one at the pose.
      check_last_is_fresh(objective, res.pose, ws.last);
      if (max_it == 50) {
        hyx_passes += counter.with;
        exact_passes += counter.total;
      }
    }
  }
  CHECK(converged >= 12);
  CHECK(cut >= 3);                       // cut short on an exact linearization: the one made again
  CHECK(hyx_passes <= 2 * 12);           // at most two per refinement ...
  CHECK(hyx_passes < exact_passes / 2);  // ... against four to six linearizations each

  // Without the request, none holds H_yx.
  const auto scene = cp_test::random_scene(rng, 64, cam);
  cp::PinholeObjective<cp::HuberLoss> objective(cam, scene.points_obj, cp::HuberLoss(1.345));
  const auto x = noisy(scene.keypoints, rng, 2.0);
  for (std::size_t n = 0; n < x.size(); ++n) objective.observe(n, x[n], Eigen::Matrix2d::Identity() / 4.0);
  HyxCounter counter{&objective};
  cp::RefineWorkspace ws;
  REQUIRE(cp::refine_pose(counter, perturbed(scene.pose, rng, 0.05, 0.02), {}, ws).ok());
  CHECK(counter.with == 0);
  CHECK_FALSE(ws.last.with_H_yx);
}
