// Tests for ift/ift.hpp, ift/ift_fast.hpp and ift/local_chart.hpp. The one that matters: the
// IFT Jacobian against central differences of the solver itself.
#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <vector>

#include <Eigen/Core>
#include <unsupported/Eigen/AutoDiff>

#include "conformal_pose/ift/ift.hpp"
#include "conformal_pose/ift/ift_adjoint.hpp"
#include "conformal_pose/ift/ift_dynamic.hpp"
#include "conformal_pose/rotation/tangent_chart.hpp"
#include "conformal_pose/pnp/refine.hpp"
#include "test_util.hpp"

namespace cp = conformal_pose;

namespace {

template <class Loss>
using Term = cp::ReprojectionTerm<cp::PinholeCamera<double>, Loss>;

template <class Loss>
Loss make_loss();
template <>
cp::QuadraticLoss make_loss<cp::QuadraticLoss>() {
  return cp::QuadraticLoss{};
}
template <>
cp::HuberLoss make_loss<cp::HuberLoss>() {
  return cp::HuberLoss(1.345);
}
template <>
cp::CauchyLoss make_loss<cp::CauchyLoss>() {
  return cp::CauchyLoss(2.0);
}

/// A noisy scene: anisotropic predicted covariances (std lognormal around 2 px), actual errors
/// 1.5x the predicted ones (so that Huber sees residuals on both sides of delta), W = Sigma^-1.
struct Problem {
  cp_test::Scene scene;
  std::vector<Eigen::Vector2d> keypoints;
  std::vector<Eigen::Matrix2d> W;
};

Problem make_problem(std::mt19937_64& rng, int N, double noise_factor = 1.5) {
  const auto cam = cp_test::linemod_camera();
  Problem pb;
  pb.scene = cp_test::random_scene(rng, N, cam);
  std::normal_distribution<double> n01(0.0, 1.0);
  std::uniform_real_distribution<double> uang(0.0, 3.14159);
  for (int n = 0; n < N; ++n) {
    const double s1 = 2.0 * std::exp(0.3 * n01(rng)), s2 = 2.0 * std::exp(0.3 * n01(rng));
    const double a = uang(rng);
    Eigen::Matrix2d Rot;
    Rot << std::cos(a), -std::sin(a), std::sin(a), std::cos(a);
    const Eigen::Matrix2d L = Rot * Eigen::Vector2d(s1, s2).asDiagonal();
    const Eigen::Matrix2d Sigma = L * L.transpose();
    pb.W.push_back(Sigma.inverse());
    pb.keypoints.push_back(pb.scene.keypoints[n] + noise_factor * L * Eigen::Vector2d(n01(rng), n01(rng)));
  }
  return pb;
}

template <class Loss>
std::vector<Term<Loss>> make_terms(const Problem& pb, const Loss& loss) {
  std::vector<Term<Loss>> terms;
  for (std::size_t n = 0; n < pb.W.size(); ++n) {
    Term<Loss> t;
    t.z = pb.scene.points_obj[n];
    t.W = pb.W[n];
    t.camera = cp_test::linemod_camera();
    t.loss = loss;
    terms.push_back(t);
  }
  return terms;
}

/// The built-in objective on pb with a skewed LINEMOD camera (every skew term counts), observed.
template <class Loss>
struct SkewedObjective {
  cp::PinholeCamera<double> camera;
  std::vector<Eigen::Vector3d> points;
  cp::PinholeObjective<Loss> objective;
  SkewedObjective(const Problem& pb, const Loss& loss)
      : camera(cp_test::linemod_camera().fx(), cp_test::linemod_camera().fy(), cp_test::linemod_camera().cx(),
               cp_test::linemod_camera().cy(), 3.5),
        points(pb.scene.points_obj),
        objective(camera, points, loss) {
    for (std::size_t n = 0; n < points.size(); ++n) objective.observe(n, pb.keypoints[n], pb.W[n]);
  }
};

cp::RefineOptions tight() {
  cp::RefineOptions o;
  // The remaining gradient is worth ~1e-12 px of keypoint shift per term: far below h = 1e-3 px
  // (a looser solve leaves an error proportional to h, i.e. a constant relative FD error).
  o.gradient_tolerance = 1e-12;
  o.max_iterations = 200;
  return o;
}

/// Whitened residual norms at a pose.
template <class Loss>
std::vector<double> whitened_norms(const std::vector<Term<Loss>>& terms, const std::vector<Eigen::Vector2d>& x,
                                   const cp::Pose<double>& pose) {
  std::vector<double> e;
  for (std::size_t n = 0; n < terms.size(); ++n) {
    const Eigen::Vector2d r = terms[n].camera(Eigen::Vector3d(pose.transform(terms[n].z))) - x[n];
    e.push_back(std::sqrt(r.dot(terms[n].W * r)));
  }
  return e;
}

/// A solved problem; for Huber, re-drawn until every residual is at least `margin` (whitened)
/// away from the kink and both sides of it are populated.
template <class Loss>
struct Solved {
  Problem pb;
  std::vector<Term<Loss>> terms;
  cp::Pose<double> pose;
};

template <class Loss>
Solved<Loss> solved_problem(std::mt19937_64& rng, int N, const Loss& loss) {
  for (int attempt = 0; attempt < 200; ++attempt) {
    Solved<Loss> s;
    s.pb = make_problem(rng, N);
    s.terms = make_terms(s.pb, loss);
    const auto res = cp::refine_pose(s.terms, s.pb.keypoints, s.pb.scene.pose, tight());
    if (!res.ok()) continue;
    s.pose = res.pose;
    if (std::is_same<Loss, cp::HuberLoss>::value) {
      const double delta = cp::HuberLoss(1.345).delta;
      int above = 0;
      bool near_kink = false;
      for (double e : whitened_norms(s.terms, s.pb.keypoints, s.pose)) {
        if (std::abs(e - delta) < 0.05) near_kink = true;
        if (e > delta) ++above;
      }
      if (near_kink || above == 0 || above == N) continue;
    }
    return s;
  }
  FAIL("could not build a solved problem");
  return {};
}

/// max over rows of |A_row - B_row|_inf / |B_row|_inf: relative per row (rotation rows and
/// translation rows differ in scale).
template <class A, class B>
double row_relative_error(const Eigen::MatrixBase<A>& a, const Eigen::MatrixBase<B>& b) {
  double worst = 0.0;
  for (Eigen::Index i = 0; i < a.rows(); ++i) {
    const double scale = b.row(i).cwiseAbs().maxCoeff();
    worst = std::max(worst, (a.row(i) - b.row(i)).cwiseAbs().maxCoeff() / scale);
  }
  return worst;
}

/// The whole objective as one function, for the dynamic fallback.
template <class Loss>
struct WholeObjective {
  const std::vector<Term<Loss>>* terms;
  template <class T>
  T operator()(const Eigen::Matrix<T, 3, 3>& R, const Eigen::Matrix<T, 3, 1>& t,
               const Eigen::Matrix<T, Eigen::Dynamic, 1>& x_all) const {
    T sum(0);
    for (std::size_t n = 0; n < terms->size(); ++n) {
      const Eigen::Matrix<T, 2, 1> x(x_all(static_cast<Eigen::Index>(2 * n)), x_all(static_cast<Eigen::Index>(2 * n + 1)));
      sum = sum + (*terms)[n](R, t, x);
    }
    return sum;
  }
};

}  // namespace

TEMPLATE_TEST_CASE("IFT Jacobian equals central differences of the solver", "[ift]", cp::QuadraticLoss, cp::HuberLoss,
                   cp::CauchyLoss) {
  auto rng = cp_test::rng_for_test();
  const TestType loss = make_loss<TestType>();
  for (int N : {4, 8, 16, 64}) {
    CAPTURE(N);
    const auto s = solved_problem(rng, N, loss);
    const auto ift = cp::ift_jacobian_fast(s.terms, s.pb.keypoints, s.pose);
    REQUIRE(ift.status == cp::IftStatus::Success);
    // The residual is not zero, so the curvature term matters (checked in the GN test below).
    REQUIRE(whitened_norms(s.terms, s.pb.keypoints, s.pose)[0] > 1e-3);

    const double h = 1e-3;  // px; truncation O(h^2), solver floor ~1e-15 / h
    Eigen::Matrix<double, 6, Eigen::Dynamic> J_fd(6, 2 * N);
    for (int j = 0; j < 2 * N; ++j) {
      auto xp = s.pb.keypoints, xm = s.pb.keypoints;
      xp[j / 2](j % 2) += h;
      xm[j / 2](j % 2) -= h;
      const auto rp = cp::refine_pose(s.terms, xp, s.pose, tight());
      const auto rm = cp::refine_pose(s.terms, xm, s.pose, tight());
      REQUIRE(rp.ok());
      REQUIRE(rm.ok());
      J_fd.col(j) = (cp::tangent_difference(rp.pose, s.pose) - cp::tangent_difference(rm.pose, s.pose)) / (2.0 * h);
    }
    const double err = row_relative_error(ift.J_pose_keypoints, J_fd);
    CAPTURE(err);
    CHECK(err < 1e-5);
  }
}

TEMPLATE_TEST_CASE("IFT adjoint: dL/dx is J^T g, dL/dW matches central differences of the solver", "[ift]",
                   cp::QuadraticLoss, cp::HuberLoss, cp::CauchyLoss) {
  auto rng = cp_test::rng_for_test();
  const TestType loss = make_loss<TestType>();
  std::normal_distribution<double> n01(0.0, 1.0);
  for (int N : {5, 16}) {
    CAPTURE(N);
    const auto s = solved_problem(rng, N, loss);
    const auto ift = cp::ift_jacobian_fast(s.terms, s.pb.keypoints, s.pose);
    REQUIRE(ift.ok());
    cp::Vector6d g;
    for (int k = 0; k < 6; ++k) g(k) = n01(rng) * (k < 3 ? 1.0 : 10.0);  // per rad, per m
    cp::Vector6d v;
    REQUIRE(cp::ift_adjoint_direction(ift.H_yy, g, v));
    CHECK((ift.H_yy * v - g).norm() <= 1e-10 * g.norm());
    const Eigen::VectorXd Jg = ift.J_pose_keypoints.transpose() * g;
    const double h = 1e-4;  // relative to |W_n|: truncation O(h^2), solver floor ~1e-15 / h
    for (int n = 0; n < N; ++n) {
      CAPTURE(n);
      const cp::PinholeTermAdjoint a = cp::pinhole_term_adjoint(s.terms[n], s.pose, s.pb.keypoints[n], v);
      REQUIRE(a.in_front);
      CHECK(a.depth == (s.pose.R * s.terms[n].z + s.pose.t)(2));
      CHECK((a.x - Jg.segment<2>(2 * n)).norm() <= 1e-10 * Jg.norm());
      CHECK(a.W(0, 1) == a.W(1, 0));
      // A symmetric direction E of W_n: L(W + tE) = g . y*(W + tE), by re-solving.
      Eigen::Matrix2d E;
      E << n01(rng), n01(rng), 0.0, n01(rng);
      E(1, 0) = E(0, 1);
      E *= h * s.terms[n].W.norm();
      double L[2];
      for (int side = 0; side < 2; ++side) {
        auto terms = s.terms;
        terms[n].W += side == 0 ? E : Eigen::Matrix2d(-E);
        const auto re = cp::refine_pose(terms, s.pb.keypoints, s.pose, tight());
        REQUIRE(re.ok());
        L[side] = g.dot(cp::tangent_difference(re.pose, s.pose));
      }
      const double fd = (L[0] - L[1]) / 2.0, exact = a.W.cwiseProduct(E).sum();
      CAPTURE(fd, exact);
      CHECK(std::abs(fd - exact) <= 1e-5 * std::abs(exact) + 1e-12 * g.norm());
    }
    // The same term mirrored behind the camera (and at depth 0): no gradient, its depth reported.
    for (const double depth : {-1.0, 0.0}) {
      CAPTURE(depth);
      auto mirrored = s.pose;
      mirrored.t(2) = depth - (mirrored.R * s.terms[0].z)(2);
      const cp::PinholeTermAdjoint b = cp::pinhole_term_adjoint(s.terms[0], mirrored, s.pb.keypoints[0], v);
      CHECK_FALSE(b.in_front);
      CHECK(b.depth == (mirrored.R * s.terms[0].z + mirrored.t)(2));
      CHECK(b.x.isZero(0.0));
      CHECK(b.W.isZero(0.0));
    }
  }
}

TEST_CASE("IFT adjoint direction refuses what is not an SPD Hessian", "[ift]") {
  cp::Matrix6d H = cp::Matrix6d::Identity();
  const cp::Vector6d g = cp::Vector6d::Ones();
  cp::Vector6d v = cp::Vector6d::Constant(7.0);
  H(2, 2) = -1.0;
  CHECK_FALSE(cp::ift_adjoint_direction(H, g, v));
  H(2, 2) = 1.0;
  H(0, 1) = H(1, 0) = 2.0;  // positive diagonal, indefinite
  CHECK_FALSE(cp::ift_adjoint_direction(H, g, v));
  H(0, 1) = H(1, 0) = std::numeric_limits<double>::quiet_NaN();
  CHECK_FALSE(cp::ift_adjoint_direction(H, g, v));
  CHECK(v == cp::Vector6d::Constant(7.0));  // unchanged on refusal
  CHECK_FALSE(cp::ift_adjoint_direction(cp::Matrix6d::Identity(), cp::Vector6d::Constant(NAN), v));
  REQUIRE(cp::ift_adjoint_direction(4.0 * cp::Matrix6d::Identity(), g, v));
  CHECK((v - 0.25 * g).norm() <= 1e-15);
}

TEMPLATE_TEST_CASE("generic nested-autodiff IFT equals the exact fast path", "[ift]", cp::QuadraticLoss, cp::HuberLoss,
                   cp::CauchyLoss) {
  auto rng = cp_test::rng_for_test();
  const TestType loss = make_loss<TestType>();
  for (int N : {4, 8, 16, 64}) {
    CAPTURE(N);
    const auto s = solved_problem(rng, N, loss);
    const auto fast = cp::ift_jacobian_fast(s.terms, s.pb.keypoints, s.pose);
    const auto gen = cp::ift_jacobian(s.terms, s.pb.keypoints, s.pose);
    REQUIRE(fast.ok());
    REQUIRE(gen.ok());
    CHECK(row_relative_error(gen.J_pose_keypoints, fast.J_pose_keypoints) < 1e-9);
    CHECK(cp_test::max_abs_diff(gen.H_yy, fast.H_yy) <= 1e-9 * fast.H_yy.cwiseAbs().maxCoeff());
    CHECK(std::abs(gen.gradient_norm - fast.gradient_norm) <= 1e-9 * (1.0 + fast.gradient_norm));
  }
}

TEST_CASE("dynamic-size fallback equals the generic path", "[ift]") {
  auto rng = cp_test::rng_for_test();
  for (int N : {4, 8}) {
    const auto s = solved_problem(rng, N, cp::HuberLoss(1.345));
    const auto gen = cp::ift_jacobian(s.terms, s.pb.keypoints, s.pose);
    const auto dyn = cp::ift_jacobian_dynamic(WholeObjective<cp::HuberLoss>{&s.terms}, s.pb.keypoints, s.pose);
    REQUIRE(gen.ok());
    REQUIRE(dyn.ok());
    CHECK(row_relative_error(dyn.J_pose_keypoints, gen.J_pose_keypoints) < 1e-9);
    CHECK(cp_test::max_abs_diff(dyn.H_yy, gen.H_yy) <= 1e-9 * gen.H_yy.cwiseAbs().maxCoeff());
  }
}

namespace {

/// sum_k w_k d2 r_k / dy2 of one reprojection residual, computed independently of ift/: nested
/// autodiff through the EXACT exponential chart R = Exp(delta) R_hat and the camera functor.
Eigen::Matrix<double, 6, 6> residual_curvature_reference(const cp::PinholeCamera<double>& cam, const cp::Pose<double>& pose,
                                                        const Eigen::Vector3d& z, const Eigen::Vector2d& x,
                                                        const Eigen::Vector2d& w) {
  using In = Eigen::AutoDiffScalar<Eigen::Matrix<double, 6, 1>>;
  using Out = Eigen::AutoDiffScalar<Eigen::Matrix<In, 6, 1>>;
  Eigen::Matrix<Out, 6, 1> y;
  for (int i = 0; i < 6; ++i) {
    y(i).value() = In(0.0, 6, i);
    y(i).derivatives().setZero();
    y(i).derivatives()(i) = In(1.0);
  }
  const Eigen::Matrix<Out, 3, 1> d = y.head<3>();
  const Eigen::Matrix<Out, 3, 3> E = cp::so3_exp(d);
  const Eigen::Matrix<Out, 3, 1> q = (pose.R * z).cast<Out>();
  Eigen::Matrix<Out, 3, 1> p = E * q;
  for (int k = 0; k < 3; ++k) p(k) = p(k) + y(3 + k) + Out(pose.t(k));
  const Eigen::Matrix<Out, 2, 1> r = cam(p) - x.cast<Out>();
  Eigen::Matrix<double, 6, 6> T = Eigen::Matrix<double, 6, 6>::Zero();
  for (int k = 0; k < 2; ++k)
    for (int i = 0; i < 6; ++i) T.row(i) += w(k) * r(k).derivatives()(i).derivatives().transpose();
  return T;
}

}  // namespace

TEMPLATE_TEST_CASE("Gauss-Newton differs from exact by exactly the residual-curvature term", "[ift]", cp::QuadraticLoss,
                   cp::HuberLoss, cp::CauchyLoss) {
  auto rng = cp_test::rng_for_test();
  const TestType loss = make_loss<TestType>();
  for (int N : {4, 16}) {
    const auto s = solved_problem(rng, N, loss);
    const auto ex = cp::ift_jacobian_fast(s.terms, s.pb.keypoints, s.pose, {}, cp::HessianKind::Exact);
    const auto gn = cp::ift_jacobian_fast(s.terms, s.pb.keypoints, s.pose, {}, cp::HessianKind::GaussNewton);
    REQUIRE(ex.ok());
    REQUIRE(gn.ok());
    // The documented term: sum_n 2 rho'(s_n) sum_k (W_n r_n)_k d2 r_nk / dy2.
    Eigen::Matrix<double, 6, 6> T2 = Eigen::Matrix<double, 6, 6>::Zero();
    for (int n = 0; n < N; ++n) {
      const auto& t = s.terms[n];
      const Eigen::Vector2d r = t.camera(Eigen::Vector3d(s.pose.transform(t.z))) - s.pb.keypoints[n];
      const Eigen::Vector2d w = t.W * r;
      T2 += 2.0 * t.loss.d1(r.dot(w)) * residual_curvature_reference(t.camera, s.pose, t.z, s.pb.keypoints[n], w);
    }
    const double hscale = ex.H_yy.cwiseAbs().maxCoeff();
    CHECK(cp_test::max_abs_diff(Eigen::Matrix<double, 6, 6>(ex.H_yy - gn.H_yy), T2) <= 1e-9 * hscale);
    // The term is not negligible with noisy keypoints, so the check above has teeth.
    CHECK(T2.cwiseAbs().maxCoeff() > 1e-5 * hscale);
    // H_yx is shared: J_GN = -(H_exact - T2)^-1 H_yx with H_yx = -H_exact J_exact.
    const Eigen::MatrixXd H_yx = -ex.H_yy * ex.J_pose_keypoints;
    const Eigen::MatrixXd J_gn_ref = -(ex.H_yy - T2).ldlt().solve(H_yx);
    CHECK(row_relative_error(gn.J_pose_keypoints, J_gn_ref) < 1e-8);
    CHECK(row_relative_error(gn.J_pose_keypoints, ex.J_pose_keypoints) > 1e-7);
  }
}

TEST_CASE("first-order property: pose(x + w) ~ pose(x) + J w", "[ift]") {
  auto rng = cp_test::rng_for_test();
  std::normal_distribution<double> n01(0.0, 1.0);
  const auto s = solved_problem(rng, 9, cp::HuberLoss(1.345));
  const auto ift = cp::ift_jacobian_fast(s.terms, s.pb.keypoints, s.pose);
  REQUIRE(ift.ok());
  Eigen::VectorXd w(18);
  for (int j = 0; j < 18; ++j) w(j) = n01(rng);
  double prev_err = 0.0;
  for (double scale : {1e-2, 1e-3}) {
    auto x = s.pb.keypoints;
    for (int j = 0; j < 18; ++j) x[j / 2](j % 2) += scale * w(j);
    const auto r = cp::refine_pose(s.terms, x, s.pose, tight());
    REQUIRE(r.ok());
    const cp::Vector6d dy = cp::tangent_difference(r.pose, s.pose);
    const cp::Vector6d lin = ift.J_pose_keypoints * (scale * w);
    const double err = (dy - lin).norm();
    CAPTURE(scale, err, lin.norm());
    CHECK(err < 1e-2 * lin.norm());
    if (prev_err > 0.0) CHECK(err < 0.05 * prev_err);  // second order: 10x smaller w, ~100x smaller error
    prev_err = err;
  }
}

TEST_CASE("IFT refuses at a non-stationary pose", "[ift]") {
  auto rng = cp_test::rng_for_test();
  const auto s = solved_problem(rng, 8, cp::CauchyLoss(2.0));
  cp::Pose<double> off = s.pose;
  off.t(0) += 1e-3;
  const auto fast = cp::ift_jacobian_fast(s.terms, s.pb.keypoints, off);
  const auto gen = cp::ift_jacobian(s.terms, s.pb.keypoints, off);
  for (const auto* r : {&fast, &gen}) {
    CHECK(r->status == cp::IftStatus::NotStationary);
    CHECK(r->gradient_norm > 1e-6 * r->gradient_scale);
    CHECK(r->gradient_scale > 0.0);
    CHECK(r->message.find("gradient norm") != std::string::npos);
    CHECK(r->J_pose_keypoints.hasNaN());
  }
  // A looser option accepts the same pose.
  cp::IftOptions loose;
  loose.max_gradient_norm = 2.0 * fast.gradient_norm / fast.gradient_scale;
  CHECK(cp::ift_jacobian_fast(s.terms, s.pb.keypoints, off, loose).ok());
  cp::IftOptions absolute;
  absolute.relative_gradient_test = false;
  absolute.max_gradient_norm = 0.5 * fast.gradient_norm;
  CHECK(cp::ift_jacobian_fast(s.terms, s.pb.keypoints, s.pose, absolute).ok());  // solved pose: ~0
  CHECK(cp::ift_jacobian_fast(s.terms, s.pb.keypoints, off, absolute).status == cp::IftStatus::NotStationary);
}

TEST_CASE("refine_pose output passes the IFT stationarity test at every N", "[ift]") {
  auto rng = cp_test::rng_for_test();
  for (int N : {3, 9, 64, 256}) {
    CAPTURE(N);
    const auto pb = make_problem(rng, N);
    const auto terms = make_terms(pb, cp::HuberLoss(1.345));
    const auto res = cp::refine_pose(terms, pb.keypoints, pb.scene.pose);  // default options
    REQUIRE(res.ok());
    const auto ift = cp::ift_jacobian_fast(terms, pb.keypoints, res.pose);
    CAPTURE(ift.message);
    CHECK(ift.ok());
    CHECK(std::abs(ift.gradient_norm - res.gradient_norm) <= 1e-6 * ift.gradient_scale);
  }
}

TEST_CASE("IFT refuses degenerate geometry with the condition number", "[ift]") {
  const auto cam = cp_test::linemod_camera();
  cp::Pose<double> pose;
  pose.R = cp::so3_exp(Eigen::Vector3d(0.2, -0.1, 0.3));
  pose.t = Eigen::Vector3d(0.02, -0.01, 1.0);
  auto build = [&](const std::vector<Eigen::Vector3d>& pts) {
    std::vector<Term<cp::HuberLoss>> terms;
    std::vector<Eigen::Vector2d> x;
    for (const auto& p : pts) {
      Term<cp::HuberLoss> t;
      t.z = p;
      t.camera = cam;
      t.W = Eigen::Matrix2d::Identity() / 4.0;
      terms.push_back(t);
      x.push_back(cam(Eigen::Vector3d(pose.transform(p))));  // zero residual: stationary
    }
    return std::make_pair(terms, x);
  };
  const Eigen::Vector3d a(0.01, -0.02, 0.03), b(0.05, 0.03, -0.02);
  const std::vector<Eigen::Vector3d> collinear = {a, a + b, a + 2.0 * b, a - 1.5 * b};
  const std::vector<Eigen::Vector3d> coincident(5, a);
  for (const auto* pts : {&collinear, &coincident}) {
    const auto [terms, x] = build(*pts);
    for (bool exact_cond : {false, true}) {
      cp::IftOptions opt;
      opt.exact_condition_number = exact_cond;
      const auto fast = cp::ift_jacobian_fast(terms, x, pose, opt);
      const auto gen = cp::ift_jacobian(terms, x, pose, opt);
      for (const auto* r : {&fast, &gen}) {
        CHECK(r->status == cp::IftStatus::IllConditioned);
        CHECK(r->condition_number > 1e12);
        CHECK(r->message.find("condition number") != std::string::npos);
        CHECK(r->J_pose_keypoints.hasNaN());
      }
    }
  }
}

TEST_CASE("IFT never returns NaN with Success, and flags non-finite input", "[ift]") {
  auto rng = cp_test::rng_for_test();
  cp::IftResult out;  // reused: also checks that storage is recycled across calls
  for (int rep = 0; rep < 30; ++rep) {
    const int N = 3 + rep % 7;
    const auto s = solved_problem(rng, N, cp::CauchyLoss(2.0));
    cp::ift_jacobian_fast(s.terms, s.pb.keypoints, s.pose, out);
    if (out.ok()) {
      CHECK(cp::detail::all_finite(out.J_pose_keypoints));
      CHECK(std::isfinite(out.condition_number));
      CHECK(out.condition_number <= cp::IftOptions{}.max_condition_number);
    } else {
      CHECK(!out.message.empty());
    }
  }
  const auto s = solved_problem(rng, 8, cp::HuberLoss(1.345));
  cp::ift_jacobian_fast(s.terms, s.pb.keypoints, s.pose, out);
  REQUIRE(out.ok());
  const double* storage = out.J_pose_keypoints.data();
  cp::ift_jacobian_fast(s.terms, s.pb.keypoints, s.pose, out);
  CHECK(out.J_pose_keypoints.data() == storage);

  auto bad = s.pb.keypoints;
  bad[3](1) = std::numeric_limits<double>::quiet_NaN();
  CHECK(cp::ift_jacobian_fast(s.terms, bad, s.pose).status == cp::IftStatus::NonFinite);
  CHECK(cp::ift_jacobian(s.terms, bad, s.pose).status == cp::IftStatus::NonFinite);
  cp::Pose<double> behind = s.pose;
  behind.t(2) = -1.0;
  CHECK(cp::ift_jacobian_fast(s.terms, s.pb.keypoints, behind).status == cp::IftStatus::PointBehindCamera);
  CHECK_THROWS_AS(cp::ift_jacobian(s.terms, std::vector<Eigen::Vector2d>(3), s.pose), cp::invalid_argument);

  // Finite H_yy^-1 and H_yx whose product overflows in one entry: J is checked (a pass over it only
  // when |H_inv| row sums times gradient_scale overflow), and the refusal leaves NaN, not a
  // half-finite J.
  cp::Linearization lin;
  lin.with_H_yx = true;
  lin.prepare(5, cp::HessianKind::Exact);
  lin.H_yy = 1e-6 * cp::Matrix6d::Identity();
  lin.H_yx.setConstant(1.0);
  lin.gradient_scale = lin.H_yx.cwiseAbs().sum();
  lin.finish();
  REQUIRE(lin.ok());
  cp::Linearization big = lin;
  big.H_yx(4, 7) = 1e303;  // times H_inv = 1e6: inf
  big.gradient_scale = big.H_yx.cwiseAbs().sum();  // as objectives sum it (Linearization)
  cp::IftResult over;
  cp::ift_from_linearization(big, over);
  CHECK(over.status == cp::IftStatus::NonFinite);
  CHECK_THAT(over.message, Catch::Matchers::Contains("non-finite Jacobian"));
  CHECK_FALSE(over.jacobian_formed);
  CHECK(over.J_pose_keypoints.hasNaN());
  cp::IftResult fine;
  cp::ift_from_linearization(lin, fine);
  REQUIRE(fine.ok());
  CHECK(fine.jacobian_formed);
  CHECK(fine.J_pose_keypoints.isApproxToConstant(-1e6));
}

TEST_CASE("condition-number estimate agrees with the eigen-decomposition", "[ift]") {
  auto rng = cp_test::rng_for_test();
  for (int rep = 0; rep < 10; ++rep) {
    const auto s = solved_problem(rng, 6 + rep, cp::QuadraticLoss{});
    cp::IftOptions ex;
    ex.exact_condition_number = true;
    const auto a = cp::ift_jacobian_fast(s.terms, s.pb.keypoints, s.pose);
    const auto b = cp::ift_jacobian_fast(s.terms, s.pb.keypoints, s.pose, ex);
    REQUIRE(a.ok());
    REQUIRE(b.ok());
    CHECK(a.condition_number <= b.condition_number * (1.0 + 1e-12));  // a lower bound
    CHECK(a.condition_number >= 0.5 * b.condition_number);
  }
}

TEST_CASE("local chart: polynomial rotation matches Exp to second order, retract/difference invert", "[ift]") {
  auto rng = cp_test::rng_for_test();
  const Eigen::Matrix3d R_hat = cp_test::random_rotation(rng);
  const Eigen::Vector3d d(0.3, -0.2, 0.1);
  for (double eps : {1e-2, 1e-3}) {
    const Eigen::Vector3d de = eps * d;
    const double err = (cp::tangent_rotation_polynomial(de, R_hat) - cp::so3_exp(de) * R_hat).cwiseAbs().maxCoeff();
    CAPTURE(eps, err);
    CHECK(err < 0.1 * eps * eps);  // third order: |d|^3 / 6 ~ 0.02 eps^3 << 0.1 eps^2
    CHECK(err > 0.0);
  }
  cp::Pose<double> p;
  p.R = R_hat;
  p.t = Eigen::Vector3d(0.1, 0.2, 1.0);
  cp::Vector6d y;
  y << 0.1, -0.3, 0.2, 0.01, -0.02, 0.03;
  CHECK(cp_test::near(cp::tangent_difference(cp::tangent_retract(p, y), p), y, 1e-12));
}

TEST_CASE("seeded rotation jet equals the polynomial chart evaluated in nested autodiff", "[ift]") {
  using Outer = cp::detail::JetOuter;
  using Inner = cp::detail::JetInner;
  auto rng = cp_test::rng_for_test();
  const Eigen::Matrix3d R_hat = cp_test::random_rotation(rng);
  Eigen::Matrix<Outer, 3, 1> d;
  for (int i = 0; i < 3; ++i) {
    d(i).value() = Inner(0.0, 8, i);
    d(i).derivatives().setZero();
    d(i).derivatives()(i) = Inner(1.0);
  }
  const Eigen::Matrix<Outer, 3, 3> evaluated = cp::tangent_rotation_polynomial(d, R_hat);
  const Eigen::Matrix<Outer, 3, 3> seeded = cp::detail::seed_chart_rotation<Outer>(R_hat, 8);
  double worst = 0.0, largest_second = 0.0;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) {
      const Outer& a = evaluated(i, j);
      const Outer& b = seeded(i, j);
      worst = std::max(worst, std::abs(a.value().value() - b.value().value()));
      worst = std::max(worst, (a.value().derivatives() - b.value().derivatives()).cwiseAbs().maxCoeff());
      for (int k = 0; k < 6; ++k) {
        worst = std::max(worst, std::abs(a.derivatives()(k).value() - b.derivatives()(k).value()));
        worst = std::max(worst, (a.derivatives()(k).derivatives() - b.derivatives()(k).derivatives()).cwiseAbs().maxCoeff());
        largest_second = std::max(largest_second, b.derivatives()(k).derivatives().cwiseAbs().maxCoeff());
      }
    }
  CHECK(worst < 1e-15);
  CHECK(largest_second > 0.1);  // the second-order part is really there
}

TEST_CASE("times_constant equals x * T(c) in value and every derivative, at any nesting", "[ift]") {
  using Outer = cp::detail::JetOuter;
  using Inner = cp::detail::JetInner;
  CHECK(cp::times_constant(3.0, -0.25) == -0.75);
  CHECK(cp::times_constant(3.0f, 0.5) == 1.5f);
  const Inner a(2.0, 8, 3);
  const Inner ia = cp::times_constant(a * a, 1.5);  // an expression argument
  CHECK(ia.value() == 6.0);
  CHECK(ia.derivatives()(3) == 6.0);
  CHECK(ia.derivatives().cwiseAbs().sum() == 6.0);
  Outer o;
  o.value() = Inner(2.0, 8, 1);
  o.derivatives().setZero();
  o.derivatives()(4) = Inner(1.0, 8, 1);  // a nonzero second derivative d2/dy4 dv1 = 1
  const Outer p = o * o;
  const Outer lhs = cp::times_constant(p, -3.0);
  const Outer rhs = p * Outer(-3.0);
  CHECK(lhs.value().value() == rhs.value().value());
  CHECK(lhs.value().derivatives() == rhs.value().derivatives());
  double second = 0.0;
  for (int k = 0; k < 6; ++k) {
    CHECK(lhs.derivatives()(k).value() == rhs.derivatives()(k).value());
    CHECK(lhs.derivatives()(k).derivatives() == rhs.derivatives()(k).derivatives());
    second += std::abs(lhs.derivatives()(k).derivatives().sum());
  }
  CHECK(second > 0.0);
}

TEST_CASE("pinhole kernel: four-term packets add up to the scalar kernel's terms, and name a bad point in any lane",
          "[ift][linearization]") {
  auto rng = cp_test::rng_for_test();
  for (int N : {4, 9, 13}) {  // packets only, packets + 1, packets + 1 remainder of 1
    const auto s = solved_problem(rng, N, cp::HuberLoss(1.345));
    // A skewed camera (the LINEMOD one has none), so that every skew term of both kernels counts.
    auto skewed = s.terms;
    for (auto& t : skewed) t.camera = cp::PinholeCamera<double>(t.camera.fx(), t.camera.fy(), t.camera.cx(), t.camera.cy(), 3.5);
    for (cp::HessianKind kind : {cp::HessianKind::Exact, cp::HessianKind::GaussNewton, cp::HessianKind::RobustGaussNewton}) {
      const cp::PinholeTermsView<cp::HuberLoss> all{skewed.data(), s.pb.keypoints.data(), skewed.size()};
      cp::Linearization whole;
      whole.with_H_yx = true;
      REQUIRE(all.linearize(s.pose, kind, whole));
      // Term by term through the scalar kernel (a view of one term never forms a packet).
      cp::Vector6d g = cp::Vector6d::Zero();
      cp::Matrix6d H = cp::Matrix6d::Zero();
      double cost = 0.0, scale = 0.0;
      for (int n = 0; n < N; ++n) {
        const cp::PinholeTermsView<cp::HuberLoss> one{&skewed[n], &s.pb.keypoints[n], 1};
        cp::Linearization lin;
        lin.with_H_yx = true;
        REQUIRE(one.linearize(s.pose, kind, lin));
        g += lin.gradient;
        H += lin.H_yy;
        cost += lin.cost;
        scale += lin.gradient_scale;
        // Per term the same operations in the same order: equal to rounding (bit for bit unless the
        // compiler contracts products into FMAs differently in the packet code, -march=x86-64-v3).
        CHECK(cp_test::max_abs_diff(lin.H_yx, whole.H_yx.middleCols(2 * n, 2)) <= 1e-14 * lin.H_yx.cwiseAbs().maxCoeff());
      }
      CHECK(std::abs(whole.cost - cost) <= 1e-14 * cost);
      CHECK(std::abs(whole.gradient_scale - scale) <= 1e-14 * scale);
      CHECK(cp_test::max_abs_diff(whole.gradient, g) <= 1e-14 * scale);
      CHECK(cp_test::max_abs_diff(whole.H_yy, H) <= 1e-14 * H.cwiseAbs().maxCoeff());
    }
    // A point behind the camera, in each lane and in the remainder: its own index is reported.
    for (int bad = 0; bad < N; ++bad) {
      auto terms = s.terms;
      terms[bad].z = s.pose.R.transpose() * (Eigen::Vector3d(0.0, 0.0, -2.0) - s.pose.t);  // depth -2 m
      const cp::PinholeTermsView<cp::HuberLoss> view{terms.data(), s.pb.keypoints.data(), terms.size()};
      cp::Linearization lin;
      CHECK_FALSE(view.linearize(s.pose, cp::HessianKind::Exact, lin));
      CHECK(lin.status == cp::LinearizationStatus::PointBehindCamera);
      CHECK(lin.bad_index == static_cast<std::size_t>(bad));
      CHECK(lin.bad_depth == Approx(-2.0));
    }
  }
}

TEST_CASE("pinhole kernel equals the nested-autodiff TermObjective away from the optimum", "[ift][linearization]") {
  // At a stationary point the curvature's (a.q) I part sums to zero (a pinhole projection is
  // invariant to scaling p, so a_n . p_n = 0 and sum a_n = 0): only a pose off the optimum tests it.
  auto rng = cp_test::rng_for_test();
  for (int N : {5, 12}) {
    const auto s = solved_problem(rng, N, cp::HuberLoss(1.345));
    auto skewed = s.terms;
    for (auto& t : skewed) t.camera = cp::PinholeCamera<double>(t.camera.fx(), t.camera.fy(), t.camera.cx(), t.camera.cy(), 3.5);
    cp::Pose<double> off = s.pose;
    off.R = cp::so3_exp(Eigen::Vector3d(0.02, -0.015, 0.01)) * off.R;
    off.t += Eigen::Vector3d(0.004, -0.003, 0.01);
    const cp::PinholeTermsView<cp::HuberLoss> closed{skewed.data(), s.pb.keypoints.data(), skewed.size()};
    const cp::TermObjective<Term<cp::HuberLoss>> autodiff(skewed, s.pb.keypoints);
    cp::Linearization a, b;
    a.with_H_yx = b.with_H_yx = true;
    REQUIRE(closed.linearize(off, cp::HessianKind::Exact, a));
    REQUIRE(autodiff.linearize(off, cp::HessianKind::Exact, b));
    CHECK(cp_test::max_abs_diff(a.gradient, b.gradient) <= 1e-9 * b.gradient.cwiseAbs().maxCoeff());
    CHECK(cp_test::max_abs_diff(a.H_yy, b.H_yy) <= 1e-9 * b.H_yy.cwiseAbs().maxCoeff());
    CHECK(cp_test::max_abs_diff(a.H_yx, b.H_yx) <= 1e-9 * b.H_yx.cwiseAbs().maxCoeff());
    CHECK(std::abs(a.cost - b.cost) <= 1e-12 * b.cost);
  }
}

TEMPLATE_TEST_CASE("PinholeObjective's blocked kernel equals the view's gathered kernel, bit for bit", "[ift][linearization]",
                   cp::QuadraticLoss, cp::HuberLoss, cp::CauchyLoss) {
  // The objective's linearize loads its blocked copy of the terms and calls the loss's evaluate4;
  // the view gathers the same fields from the terms and calls the scalar loss lane by lane. The
  // arithmetic is the same, so the numbers are (bar FMA contraction under -march flags, which the
  // compiler may choose differently in the two inlined bodies).
#ifdef __FMA__
  const double tol = 1e-14;
#else
  const double tol = 0.0;
#endif
  auto rng = cp_test::rng_for_test();
  const TestType loss = make_loss<TestType>();
  for (int N : {3, 4, 9, 13, 64}) {
    // Any noisy problem will do (no optimum needed): Huber sees residuals on both sides of delta.
    Solved<TestType> s;
    s.pb = make_problem(rng, N);
    s.terms = make_terms(s.pb, loss);
    s.pose = s.pb.scene.pose;
    const cp::PinholeCamera<double> skewed(s.terms[0].camera.fx(), s.terms[0].camera.fy(), s.terms[0].camera.cx(),
                                           s.terms[0].camera.cy(), 3.5);
    std::vector<Eigen::Vector3d> points;
    for (const auto& t : s.terms) points.push_back(t.z);
    cp::PinholeObjective<TestType> objective(skewed, points, loss);
    for (int n = 0; n < N; ++n) objective.observe(static_cast<std::size_t>(n), s.pb.keypoints[n], s.pb.W[n]);
    cp::Pose<double> off = s.pose;  // off the optimum, where every curvature term counts
    off.R = cp::so3_exp(Eigen::Vector3d(0.01, -0.02, 0.015)) * off.R;
    for (cp::HessianKind kind : {cp::HessianKind::Exact, cp::HessianKind::GaussNewton, cp::HessianKind::RobustGaussNewton}) {
      CAPTURE(N, cp::to_string(kind));
      cp::Linearization blocked, gathered;
      blocked.with_H_yx = gathered.with_H_yx = true;
      REQUIRE(objective.linearize(off, kind, blocked));
      REQUIRE(objective.view().linearize(off, kind, gathered));
      CHECK(std::abs(blocked.cost - gathered.cost) <= tol * gathered.cost);
      CHECK(std::abs(blocked.gradient_scale - gathered.gradient_scale) <= tol * gathered.gradient_scale);
      CHECK(cp_test::max_abs_diff(blocked.gradient, gathered.gradient) <= tol * gathered.gradient_scale);
      CHECK(cp_test::max_abs_diff(blocked.H_yy, gathered.H_yy) <= tol * gathered.H_yy.cwiseAbs().maxCoeff());
      CHECK(cp_test::max_abs_diff(blocked.H_yx, gathered.H_yx) <= tol * gathered.H_yx.cwiseAbs().maxCoeff());
    }
    // A point behind the camera is named by its index in a packet lane and in the remainder alike.
    for (int bad : {0, N - 1}) {
      std::vector<Eigen::Vector3d> moved = points;
      moved[static_cast<std::size_t>(bad)] = s.pose.R.transpose() * (Eigen::Vector3d(0.0, 0.0, -2.0) - s.pose.t);
      cp::PinholeObjective<TestType> behind(skewed, moved, loss);
      cp::Linearization lin;
      CHECK_FALSE(behind.linearize(s.pose, cp::HessianKind::Exact, lin));
      CHECK(lin.status == cp::LinearizationStatus::PointBehindCamera);
      CHECK(lin.bad_index == static_cast<std::size_t>(bad));
      CHECK(lin.bad_depth == Approx(-2.0));
    }
  }
}

TEMPLATE_TEST_CASE("the AVX2 kernel gives the baseline kernel's bits in double, float rounding in single precision",
                   "[ift][linearization][isa]", cp::QuadraticLoss, cp::HuberLoss, cp::CauchyLoss) {
  // A default GCC build carries an AVX2 copy of the blocked kernel (core/kernel_isa.hpp), chosen at run
  // time; without FMA it does the baseline's operations in the baseline's order, four doubles to a
  // register instead of two. limit_kernel_isa(Baseline) holds one process to the SSE2 copy.
  CP_TEST_NEED_AVX2_KERNEL(restore);
  // A cap that is no KernelIsa is refused, and the cap stays as it was.
  CHECK_THROWS_WITH(cp::limit_kernel_isa(static_cast<cp::KernelIsa>(3)),
                    "kernel ISA cap must be KernelIsa::Baseline, KernelIsa::Avx2 or KernelIsa::Avx2Fma (got 3)");
  CHECK(cp::kernel_isa() == cp::KernelIsa::Avx2);
  auto rng = cp_test::rng_for_test();
  const TestType loss = make_loss<TestType>();
  for (int N : {3, 4, 9, 13, 36, 45, 67, 257}) {  // remainders 3, 0, 1, 1; odd block counts for the float pairs
    const Problem pb = make_problem(rng, N);
    const SkewedObjective<TestType> so(pb, loss);
    const cp::PinholeObjective<TestType>& objective = so.objective;
    cp::Pose<double> off = pb.scene.pose;
    off.R = cp::so3_exp(Eigen::Vector3d(0.01, -0.02, 0.015)) * off.R;
    off.t += Eigen::Vector3d(0.002, -0.001, 0.004);
    for (cp::HessianKind kind : {cp::HessianKind::Exact, cp::HessianKind::GaussNewton, cp::HessianKind::RobustGaussNewton}) {
      for (int precision = 0; precision < 3; ++precision) {
        CAPTURE(N, cp::to_string(kind), precision);
        const cp::Linearization base = cp_test::linearize_under(cp::KernelIsa::Baseline, objective, off, kind, precision);
        const cp::Linearization avx = cp_test::linearize_under(cp::KernelIsa::Avx2, objective, off, kind, precision);
        CHECK(avx.single_precision == base.single_precision);
        CHECK(avx.single_precision_hessian == base.single_precision_hessian);
        CHECK(avx.with_H_yx == base.with_H_yx);
        CHECK(avx.cost == base.cost);  // the cost is double on every path
        if (!base.single_precision && !base.single_precision_hessian) {
          CHECK(avx.gradient == base.gradient);
          CHECK(avx.H_yy == base.H_yy);
          CHECK(avx.gradient_scale == base.gradient_scale);
          CHECK(avx.H_yx == base.H_yx);
          continue;
        }
        // Eight float lanes against four: the float sums round in another order. Seen: 2e-8
        // (gradient), 6e-8 (H_yy), 2e-8 (scale); the bounds of the single-precision test below.
        const double scale = base.gradient_scale;
        if (base.single_precision_hessian) {
          CHECK(avx.gradient == base.gradient);  // summed in double by both
        } else {
          CHECK(cp_test::max_abs_diff(avx.gradient, base.gradient) <= 1e-7 * scale);
        }
        CHECK(cp_test::max_abs_diff(avx.H_yy, base.H_yy) <= 1e-6 * base.H_yy.cwiseAbs().maxCoeff());
        CHECK(std::abs(avx.gradient_scale - scale) <= 3e-7 * scale);
      }
    }
    // A point behind the camera is named by its index in either kernel, in a lane and in the remainder.
    for (int bad : {0, N - 1}) {
      std::vector<Eigen::Vector3d> moved = so.points;
      moved[static_cast<std::size_t>(bad)] = pb.scene.pose.R.transpose() * (Eigen::Vector3d(0.0, 0.0, -2.0) - pb.scene.pose.t);
      cp::PinholeObjective<TestType> behind(so.camera, moved, loss);
      cp::limit_kernel_isa(cp::KernelIsa::Avx2);
      cp::Linearization lin;
      CHECK_FALSE(behind.linearize(pb.scene.pose, cp::HessianKind::Exact, lin));
      CHECK(lin.status == cp::LinearizationStatus::PointBehindCamera);
      CHECK(lin.bad_index == static_cast<std::size_t>(bad));
      CHECK(lin.bad_depth == Approx(-2.0));
    }
  }
}

TEMPLATE_TEST_CASE(
    "single-precision linearization: double cost (and gradient if asked), derivatives to float rounding, declined where it must be",
    "[ift][linearization]", cp::QuadraticLoss, cp::HuberLoss, cp::CauchyLoss) {
  // The refiner's steps far from the minimum (Linearization::allow_single_precision): the cost is
  // computed in double by the same operations (bit for bit), the sums of the derivatives in float
  // packets flushed into double every 64 terms, so their error is float rounding of the terms'
  // magnitudes (~1e-7 of gradient_scale) whatever N; the n mod 4 remainder stays double. With AVX
  // the floats go eight to a register, two blocks of four terms: N = 36 and 45 end on an odd
  // number of blocks, the last one paired with zeros.
  auto rng = cp_test::rng_for_test();
  const TestType loss = make_loss<TestType>();
  const std::size_t min_terms = cp::PinholeObjective<TestType>::kSinglePrecisionMinTerms;
  double worst_g = 0.0, worst_H = 0.0, worst_scale = 0.0;
  for (int N : {static_cast<int>(min_terms) - 1, static_cast<int>(min_terms), 35, 36, 45, 67, 257, 1024}) {
    const Problem pb = make_problem(rng, N);
    const SkewedObjective<TestType> so(pb, loss);
    const cp::PinholeObjective<TestType>& objective = so.objective;
    cp::Pose<double> off = pb.scene.pose;  // off the optimum: a gradient worth a step
    off.R = cp::so3_exp(Eigen::Vector3d(0.01, -0.02, 0.015)) * off.R;
    off.t += Eigen::Vector3d(0.002, -0.001, 0.004);
    for (cp::HessianKind kind : {cp::HessianKind::Exact, cp::HessianKind::GaussNewton, cp::HessianKind::RobustGaussNewton}) {
      CAPTURE(N, cp::to_string(kind));
      cp::Linearization dbl, sgl;
      REQUIRE(objective.linearize(off, kind, dbl));
      CHECK_FALSE(dbl.single_precision);
      sgl.allow_single_precision = true;
      REQUIRE(objective.linearize(off, kind, sgl));
      CHECK(sgl.kind == kind);
      if (static_cast<std::size_t>(N) < min_terms) {
        // Too few terms to pay: declined, the double numbers (and H_yx if asked).
        CHECK_FALSE(sgl.single_precision);
        cp::Linearization with_hyx;
        with_hyx.allow_single_precision = with_hyx.with_H_yx = true;
        REQUIRE(objective.linearize(off, kind, with_hyx));
        CHECK(with_hyx.with_H_yx);
        CHECK(with_hyx.H_yx.cols() == 2 * N);
        CHECK(sgl.gradient == dbl.gradient);
        CHECK(sgl.H_yy == dbl.H_yy);
        cp::Linearization mixed;
        mixed.allow_single_precision_hessian = true;
        REQUIRE(objective.linearize(off, kind, mixed));
        CHECK_FALSE(mixed.single_precision_hessian);
        CHECK(mixed.gradient == dbl.gradient);
        CHECK(mixed.H_yy == dbl.H_yy);
        continue;
      }
      REQUIRE(sgl.single_precision);
#ifdef __FMA__
      // The compiler contracts products into FMAs where it sees fit, not always alike in the two
      // copies of the residual: the same cost to rounding (seen: 1 ulp at N = 257).
      CHECK(std::abs(sgl.cost - dbl.cost) <= 1e-14 * dbl.cost);
#else
      CHECK(sgl.cost == dbl.cost);
#endif
      const double scale = dbl.gradient_scale;
      const double g_err = cp_test::max_abs_diff(sgl.gradient, dbl.gradient) / scale;
      const double H_err = cp_test::max_abs_diff(sgl.H_yy, dbl.H_yy) / dbl.H_yy.cwiseAbs().maxCoeff();
      const double s_err = std::abs(sgl.gradient_scale - scale) / scale;
      // Seen (GCC 12): gradient 1.3e-8, H_yy 1.2e-7, scale 4.7e-8 at worst with SSE2 (1.2e-8, 1.2e-7,
      // 3.1e-8 with AVX); ~2x that at N = 1024 without the flush every 64 terms.
      CHECK(g_err <= 1e-7);
      CHECK(H_err <= 1e-6);
      CHECK(s_err <= 3e-7);
      worst_g = std::max(worst_g, g_err);
      worst_H = std::max(worst_H, H_err);
      worst_scale = std::max(worst_scale, s_err);
      // Not exact to the bit either (a kernel that ignored the request would pass the bounds above).
      CHECK(sgl.gradient != dbl.gradient);
      const cp::Vector6d sgl_gradient = sgl.gradient;
      // Asked for H_yx too: a single-precision linearization holds none and says so. Asked for a
      // single-precision H_yy as well: single precision throughout takes precedence.
      cp::Linearization with_hyx;
      with_hyx.allow_single_precision = with_hyx.with_H_yx = with_hyx.allow_single_precision_hessian = true;
      REQUIRE(objective.linearize(off, kind, with_hyx));
      CHECK(with_hyx.single_precision);
      CHECK_FALSE(with_hyx.single_precision_hessian);
      CHECK_FALSE(with_hyx.with_H_yx);
      CHECK(with_hyx.gradient == sgl_gradient);

      // A double gradient beside a single-precision H_yy (allow_single_precision_hessian, the
      // refiner's steps that cannot yet reach the gradient test): cost and gradient are the double
      // pass's, H_yy and the scale rounded as above; no H_yx either.
      cp::Linearization mixed;
      mixed.allow_single_precision_hessian = mixed.with_H_yx = true;
      REQUIRE(objective.linearize(off, kind, mixed));
      CHECK(mixed.single_precision_hessian);
      CHECK_FALSE(mixed.single_precision);
      CHECK_FALSE(mixed.with_H_yx);
#ifdef __FMA__
      // The double gradient's products may be contracted differently here too (seen: 3e-19 of the scale).
      CHECK(cp_test::max_abs_diff(mixed.gradient, dbl.gradient) <= 1e-14 * scale);
      CHECK(std::abs(mixed.cost - dbl.cost) <= 1e-14 * dbl.cost);
#else
      CHECK(mixed.gradient == dbl.gradient);
      CHECK(mixed.cost == dbl.cost);
#endif
      CHECK(cp_test::max_abs_diff(mixed.H_yy, dbl.H_yy) <= 1e-6 * dbl.H_yy.cwiseAbs().maxCoeff());
      CHECK(mixed.H_yy != dbl.H_yy);
      CHECK(std::abs(mixed.gradient_scale - scale) <= 3e-7 * scale);
      // The flags are the objective's answer for this call: the next double linearization clears them.
      for (cp::Linearization* lin : {&sgl, &mixed}) {
        lin->allow_single_precision = lin->allow_single_precision_hessian = false;
        REQUIRE(objective.linearize(off, kind, *lin));
        CHECK_FALSE(lin->single_precision);
        CHECK_FALSE(lin->single_precision_hessian);
        CHECK(lin->gradient == dbl.gradient);
        CHECK(lin->H_yy == dbl.H_yy);
      }
    }
    // A point behind the camera is named in single precision too, in a packet lane and in the remainder.
    for (int bad : {0, N / 2, N - 1}) {
      std::vector<Eigen::Vector3d> moved = so.points;
      moved[static_cast<std::size_t>(bad)] = pb.scene.pose.R.transpose() * (Eigen::Vector3d(0.0, 0.0, -2.0) - pb.scene.pose.t);
      cp::PinholeObjective<TestType> behind(so.camera, moved, loss);
      for (bool hessian_only : {false, true}) {
        cp::Linearization lin;
        (hessian_only ? lin.allow_single_precision_hessian : lin.allow_single_precision) = true;
        CHECK_FALSE(behind.linearize(pb.scene.pose, cp::HessianKind::RobustGaussNewton, lin));
        CHECK(lin.status == cp::LinearizationStatus::PointBehindCamera);
        CHECK(lin.bad_index == static_cast<std::size_t>(bad));
      }
    }
  }
  INFO("worst relative errors: gradient " << worst_g << ", H_yy " << worst_H << ", gradient_scale " << worst_scale);
  CHECK(worst_g > 0.0);
}

namespace {
/// Counts the linearizations asked for with H_yx, by kind.
struct CountingObjective {
  const cp::PinholeObjective<cp::HuberLoss>* inner;
  mutable int exact_with = 0, exact_without = 0, irls_with = 0;
  static constexpr bool has_gauss_newton = true;
  std::size_t size() const { return inner->size(); }
  bool linearize(const cp::Pose<double>& p, cp::HessianKind k, cp::Linearization& out) const {
    if (k == cp::HessianKind::Exact) (out.with_H_yx ? exact_with : exact_without)++;
    if (k != cp::HessianKind::Exact && out.with_H_yx) ++irls_with;
    return inner->linearize(p, k, out);
  }
};
}  // namespace

TEST_CASE("refiner: only exact linearizations carry H_yx (the last one always), and the IFT without J keeps H_yx and H_inv",
          "[ift][refine]") {
  auto rng = cp_test::rng_for_test();
  const auto s = solved_problem(rng, 12, cp::HuberLoss(1.345));
  std::vector<Eigen::Vector3d> points;
  for (const auto& t : s.terms) points.push_back(t.z);
  cp::PinholeObjective<cp::HuberLoss> objective(s.terms[0].camera, points, cp::HuberLoss(1.345));
  for (std::size_t n = 0; n < points.size(); ++n) objective.observe(n, s.pb.keypoints[n], s.pb.W[n]);
  CountingObjective counting{&objective};
  cp::Pose<double> start = s.pose;
  start.R = cp::so3_exp(Eigen::Vector3d(0.05, -0.04, 0.03)) * start.R;
  start.t += Eigen::Vector3d(0.01, -0.01, 0.03);
  cp::RefineWorkspace ws;
  ws.with_H_yx = true;
  const auto fit = cp::refine_pose(counting, start, tight(), ws);
  REQUIRE(fit.ok());
  CHECK(counting.irls_with == 0);
  // Only exact ones that may be the last (refine.hpp, kMayBeLast): one or two, not every one.
  CHECK(counting.exact_with >= 1);
  CHECK(counting.exact_with <= 2);
  CHECK(counting.exact_without + counting.exact_with >= 2);
  REQUIRE(ws.last.exact());
  CHECK(ws.last.with_H_yx);
  cp::IftOptions no_J;
  no_J.jacobian = false;
  cp::Linearization kept = ws.last;
  cp::IftResult a, b;
  cp::ift_from_linearization(ws.last, a);
  cp::ift_from_linearization(kept, b, no_J);
  REQUIRE(a.ok());
  REQUIRE(b.ok());
  CHECK(b.J_pose_keypoints.cols() == 0);
  CHECK(a.H_yx == b.H_yx);
  CHECK(cp_test::max_abs_diff(a.H_inv * a.H_yy, cp::Matrix6d::Identity()) <= 1e-8);
  CHECK(b.form_jacobian() == a.J_pose_keypoints);
  // The request is the workspace's and lasts; a call that ends on an IRLS linearization (started at
  // the optimum, the first linearization is IRLS and already passes the gradient test) says it
  // holds no H_yx, and the next call still fills it.
  const auto at_optimum = cp::refine_pose(counting, fit.pose, tight(), ws);
  REQUIRE(at_optimum.ok());
  CHECK(at_optimum.iterations == 0);
  CHECK_FALSE(ws.last.exact());
  CHECK_FALSE(ws.last.with_H_yx);
  REQUIRE(cp::refine_pose(counting, start, tight(), ws).ok());
  CHECK(ws.last.exact());
  CHECK(ws.last.with_H_yx);
}
