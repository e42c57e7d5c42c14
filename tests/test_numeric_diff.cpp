// Tests of testing/numeric_diff.hpp. The checks pass on the library's own losses, terms,
// objectives, parameterizations, scores and estimator. They fail, and the message names what
// failed, on deliberately broken ones, so that a passing check means something.
#include <algorithm>
#include <cmath>
#include <random>
#include <string>
#include <type_traits>
#include <vector>

#include <Eigen/Cholesky>
#include <Eigen/Core>

#include "conformal_pose/camera/pinhole.hpp"
#include "conformal_pose/camera/radial_tangential.hpp"
#include "conformal_pose/objective/losses.hpp"
#include "conformal_pose/objective/pinhole_objective.hpp"
#include "conformal_pose/objective/reprojection_term.hpp"
#include "conformal_pose/objective/term_objective.hpp"
#include "conformal_pose/pipeline/pose_estimator.hpp"
#include "conformal_pose/pnp/initializers.hpp"
#include "conformal_pose/rotation/parameterization.hpp"
#include "conformal_pose/rotation/tangent_chart.hpp"
#include "conformal_pose/scores/nonconformity_scores.hpp"
#include "conformal_pose/testing/numeric_diff.hpp"
#include "test_util.hpp"

namespace cp = conformal_pose;
namespace cpt = conformal_pose::testing;

namespace {

bool contains(const std::string& text, const std::string& part) { return text.find(part) != std::string::npos; }

const double kHuberDelta = 1.345;

/// Anisotropic covariance: standard deviations lognormal around `sigma` px, random orientation.
Eigen::Matrix2d random_covariance(std::mt19937_64& rng, double sigma = 2.0) {
  std::normal_distribution<double> n01(0.0, 1.0);
  std::uniform_real_distribution<double> angle(0.0, 3.14159);
  const double s1 = sigma * std::exp(0.3 * n01(rng)), s2 = sigma * std::exp(0.3 * n01(rng)), a = angle(rng);
  Eigen::Matrix2d rot;
  rot << std::cos(a), -std::sin(a), std::sin(a), std::cos(a);
  const Eigen::Matrix2d L = rot * Eigen::Vector2d(s1, s2).asDiagonal();
  return L * L.transpose();
}

/// x at whitened distance `e` from `projection` under covariance Sigma, in a random direction.
Eigen::Vector2d at_whitened_distance(std::mt19937_64& rng, const Eigen::Vector2d& projection, const Eigen::Matrix2d& Sigma,
                                     double e) {
  std::normal_distribution<double> n01(0.0, 1.0);
  const Eigen::Vector2d u = Eigen::Vector2d(n01(rng), n01(rng)).normalized();
  const Eigen::Matrix2d L = Sigma.llt().matrixL();
  return projection - e * (L * u);
}

cp::RadialTangentialCamera<double> radtan_camera() {
  cp::RadialTangentialCamera<double>::Coefficients d;
  d << -0.28, 0.07, 1.2e-3, -6e-4, 0.02;
  return cp::RadialTangentialCamera<double>(cp_test::linemod_camera(), d);
}

/// Cauchy with d1 1% too large.
struct WrongD1Loss {
  cp::CauchyLoss base{2.0};
  template <class T>
  T operator()(const T& s) const {
    return base(s);
  }
  double d1(double s) const { return 1.01 * base.d1(s); }
  double d2(double s) const { return base.d2(s); }
};

/// Cauchy with d2 1% too large.
struct WrongD2Loss {
  cp::CauchyLoss base{2.0};
  template <class T>
  T operator()(const T& s) const {
    return base(s);
  }
  double d1(double s) const { return base.d1(s); }
  double d2(double s) const { return 1.01 * base.d2(s); }
};

template <class T>
double plain_value(const T& x) {
  if constexpr (std::is_arithmetic<T>::value) {
    return static_cast<double>(x);
  } else {
    return plain_value(x.value());
  }
}

/// A realistic user bug: an IRLS-style weight computed from the plain value of the cost, so the
/// term is right in double but autodiff treats the weight as a constant.
struct FrozenWeightTerm {
  cp::PinholeReprojectionTerm<cp::QuadraticLoss> inner;
  template <class T>
  T operator()(const Eigen::Matrix<T, 3, 3>& R, const Eigen::Matrix<T, 3, 1>& t, const Eigen::Matrix<T, 2, 1>& x) const {
    const T c = inner(R, t, x);
    return cp::times_constant(c, 1.0 / (1.0 + plain_value(c)));
  }
};

/// EulerZYX with its Jacobian transposed.
struct TransposedEulerZYX {
  static constexpr const char* name = "euler-zyx-transposed";
  template <class Scalar>
  static Eigen::Matrix<Scalar, 3, 1> center(const Eigen::Matrix<Scalar, 3, 3>& R_hat) {
    return cp::EulerZYX::center(R_hat);
  }
  template <class Scalar>
  static Eigen::Matrix<Scalar, 3, 1> error(const Eigen::Matrix<Scalar, 3, 3>& R, const Eigen::Matrix<Scalar, 3, 3>& R_hat) {
    return cp::EulerZYX::error(R, R_hat);
  }
  template <class Scalar>
  static Eigen::Matrix<Scalar, 3, 3> J_param_tangent(const Eigen::Matrix<Scalar, 3, 3>& R_hat) {
    return Eigen::Matrix<Scalar, 3, 3>(cp::EulerZYX::J_param_tangent(R_hat).transpose());
  }
  template <class Scalar>
  static Scalar singularity_margin_deg(const Eigen::Matrix<Scalar, 3, 3>& R_hat) {
    return cp::EulerZYX::singularity_margin_deg(R_hat);
  }
};

/// Euler angles whose center is offset by 1 degree in yaw: neither absolute coordinates nor anchored.
struct OffsetCenterEulerZYX : cp::EulerZYX {
  static constexpr const char* name = "euler-zyx-offset-center";
  template <class Scalar>
  static Eigen::Matrix<Scalar, 3, 1> center(const Eigen::Matrix<Scalar, 3, 3>& R_hat) {
    Eigen::Matrix<Scalar, 3, 1> c = cp::EulerZYX::center(R_hat);
    c(0) = c(0) * Scalar(1.01);
    return c;
  }
};

/// The Euclidean score with a region twice too large.
struct DoubledEuclideanScore {
  static constexpr const char* name = "euclidean-doubled";
  static constexpr cp::RegionShape shape = cp::RegionShape::Ball;
  template <class Scalar>
  static Scalar score(const cp::KeypointGaussian<Scalar>& p, const Eigen::Matrix<Scalar, 2, 1>& x_gt) {
    return cp::EuclideanScore::score(p, x_gt);
  }
  template <class Scalar>
  static Scalar radius(const cp::KeypointGaussian<Scalar>&, Scalar q) {
    return Scalar(2) * q;
  }
};

/// The Mahalanobis score with the ball of equal area as its region: right along two directions only.
struct BallMahalanobisScore {
  static constexpr const char* name = "mahalanobis-ball";
  static constexpr cp::RegionShape shape = cp::RegionShape::Ball;
  template <class Scalar>
  static Scalar score(const cp::KeypointGaussian<Scalar>& p, const Eigen::Matrix<Scalar, 2, 1>& x_gt) {
    return cp::MahalanobisScore::score(p, x_gt);
  }
  template <class Scalar>
  static Scalar radius(const cp::KeypointGaussian<Scalar>& p, Scalar q) {
    using std::sqrt;
    return sqrt(sqrt(p.det())) * q;
  }
};

template <class Camera, class Loss>
cp::ReprojectionTerm<Camera, Loss> make_term(const Camera& camera, const Loss& loss, const Eigen::Vector3d& z,
                                             const Eigen::Matrix2d& Sigma) {
  cp::ReprojectionTerm<Camera, Loss> term;
  term.z = z;
  term.W = Sigma.inverse();
  term.camera = camera;
  term.loss = loss;
  return term;
}

/// A 9-point scene with noisy keypoints, its weights, and a pose off the minimum (so that the
/// gradient is not ~0). With `kink_margin` > 0, every whitened residual at that pose is at least
/// that far from the Huber kink (re-drawn until so).
struct ObjectiveProblem {
  cp_test::Scene scene;
  std::vector<Eigen::Vector2d> keypoints;
  std::vector<Eigen::Matrix2d> W;
  cp::Pose<double> pose;
};

template <class Camera>
ObjectiveProblem make_objective_problem(std::mt19937_64& rng, const Camera& camera, double kink_margin) {
  std::normal_distribution<double> n01(0.0, 1.0);
  for (int attempt = 0; attempt < 200; ++attempt) {
    ObjectiveProblem pb;
    pb.scene = cp_test::random_scene(rng, 9, cp_test::linemod_camera());
    pb.pose = cp::tangent_retract(pb.scene.pose, cp::Vector6d(0.01 * n01(rng), 0.01 * n01(rng), 0.01 * n01(rng),
                                                               0.003 * n01(rng), 0.003 * n01(rng), 0.01 * n01(rng)));
    bool clear = true;
    for (int n = 0; n < 9; ++n) {
      const Eigen::Matrix2d Sigma = random_covariance(rng);
      const Eigen::Vector2d proj = camera(Eigen::Vector3d(pb.scene.pose.transform(pb.scene.points_obj[n])));
      pb.keypoints.push_back(at_whitened_distance(rng, proj, Sigma, 1.5 * std::abs(n01(rng)) + 0.2));
      pb.W.push_back(Sigma.inverse());
      const Eigen::Vector2d r = camera(Eigen::Vector3d(pb.pose.transform(pb.scene.points_obj[n]))) - pb.keypoints[n];
      if (std::abs(std::sqrt(r.dot(pb.W[n] * r)) - kHuberDelta) < kink_margin) clear = false;
    }
    if (clear) return pb;
  }
  FAIL("could not draw a problem with residuals away from the Huber kink");
  return {};
}

template <class Loss>
cp::PinholeObjective<Loss> pinhole_objective(const ObjectiveProblem& pb, const std::vector<Eigen::Vector2d>& keypoints,
                                             const Loss& loss) {
  cp::PinholeObjective<Loss> objective(cp_test::linemod_camera(), pb.scene.points_obj, loss);
  for (std::size_t n = 0; n < keypoints.size(); ++n) objective.observe(n, keypoints[n], pb.W[n]);
  return objective;
}

template <class Loss>
Loss make_loss();
template <>
cp::QuadraticLoss make_loss<cp::QuadraticLoss>() {
  return cp::QuadraticLoss{};
}
template <>
cp::HuberLoss make_loss<cp::HuberLoss>() {
  return cp::HuberLoss(kHuberDelta);
}
template <>
cp::CauchyLoss make_loss<cp::CauchyLoss>() {
  return cp::CauchyLoss(2.0);
}

}  // namespace

// ---------------------------------------------------------------- losses

TEST_CASE("check_loss passes for the quadratic, Huber (both zones) and Cauchy losses", "[numeric_diff][loss]") {
  const std::vector<double> s = {0.01, 0.3, 1.0, 1.7, 2.0, 4.0, 30.0, 1e3};
  const cp::HuberLoss huber(kHuberDelta);
  const double kink = kHuberDelta * kHuberDelta;

  const auto quadratic = cpt::check_loss(cp::QuadraticLoss{}, s);
  INFO(quadratic.message);
  CHECK(quadratic.ok);
  CHECK(quadratic.checked == 2 * s.size());
  CHECK(contains(quadratic.message, "check_loss: ok"));

  // Points on both sides of the kink, and the kink itself, which is skipped.
  std::vector<double> s_huber = s;
  s_huber.push_back(kink);
  const auto h = cpt::check_loss(huber, s_huber, {kink});
  INFO(h.message);
  CHECK(h.ok);
  CHECK(h.skipped == 1);
  CHECK(h.checked == 2 * s.size());
  CHECK(contains(h.message, "kink"));
  // Both zones really were checked: d2 is 0 below the kink and negative above.
  CHECK(huber.d2(1.7) == 0.0);
  CHECK(huber.d2(2.0) < 0.0);

  const auto cauchy = cpt::check_loss(cp::CauchyLoss(2.0), s);
  INFO(cauchy.message);
  CHECK(cauchy.ok);
  CHECK(cauchy.max_rel_error < 1e-6);
}

TEST_CASE("check_loss fails on an undeclared kink inside the stencil and names it", "[numeric_diff][loss]") {
  const cp::HuberLoss huber(kHuberDelta);
  const double kink = kHuberDelta * kHuberDelta;
  // Within twice the finest step (1e-3 / 4^5 * s = 1.8e-6) of the kink every stencil crosses it.
  const double s = kink + 1e-6;
  REQUIRE(2.0 * cpt::NumericDiffOptions{}.finest_step() * s > 1e-6);
  const auto r = cpt::check_loss(huber, {s});
  INFO(r.message);
  CHECK_FALSE(r.ok);
  CHECK(contains(r.message, "d2(s="));
  CHECK(contains(r.message, "not smooth"));
  // Farther out, the finer stencils clear the kink and the check passes undeclared.
  const auto clear = cpt::check_loss(huber, {kink + 1e-3, kink - 1e-3});
  INFO(clear.message);
  CHECK(clear.ok);
  // Declared, the point is skipped, and a check of nothing is not a pass.
  const auto declared = cpt::check_loss(huber, {s}, {kink});
  CHECK_FALSE(declared.ok);
  CHECK(declared.skipped == 1);
  CHECK(contains(declared.message, "nothing was checked"));
  CHECK_THROWS_AS(cpt::check_loss(huber, {-1.0}), cp::invalid_argument);
}

namespace {
/// Huber whose packet form rounds d1 differently from its scalar d1 (0.5 delta / e instead of
/// delta / (2 e)): a last-bit difference that the kernel would turn into packet/remainder drift.
struct RoundedPacketHuber : cp::HuberLoss {
  RoundedPacketHuber() : cp::HuberLoss(kHuberDelta) {}
  void evaluate4(const Eigen::Array4d& s, Eigen::Array4d& rho, Eigen::Array4d& d1, Eigen::Array4d& d2) const {
    cp::HuberLoss::evaluate4(s, rho, d1, d2);
    const Eigen::Array4d e = s.sqrt();
    d1 = (s <= delta * delta).select(d1, (0.5 * delta) / e * (1.0 + 1e-15));
  }
};
}  // namespace

TEST_CASE("check_loss holds a loss's evaluate4 to its scalar functions bit for bit", "[numeric_diff][loss]") {
  static_assert(cp::has_evaluate4_v<cp::HuberLoss> && cp::has_evaluate4_v<cp::CauchyLoss> &&
                    cp::has_evaluate4_v<cp::QuadraticLoss> && !cp::has_evaluate4_v<WrongD1Loss>,
                "built-in losses have the packet form");
  // Five points: a full packet and one padded with the last value, both zones of Huber.
  const std::vector<double> s = {0.3, 1.0, 4.0, 30.0, 1e3};
  const auto ok = cpt::check_loss(cp::HuberLoss(kHuberDelta), s);
  INFO(ok.message);
  CHECK(ok.ok);
  const auto r = cpt::check_loss(RoundedPacketHuber{}, s);
  INFO(r.message);
  CHECK_FALSE(r.ok);
  CHECK(contains(r.message, "evaluate4 differs from the scalar functions at s=4"));
  CHECK_FALSE(contains(r.message, "at s=0.3"));  // the quadratic zone is the same
}

TEST_CASE("check_loss fails for a loss whose d1 or d2 is 1 percent off, naming which", "[numeric_diff][loss]") {
  const auto r = cpt::check_loss(WrongD1Loss{}, {0.3, 1.0, 4.0, 30.0});
  INFO(r.message);
  CHECK_FALSE(r.ok);
  CHECK(r.failed == 4);  // every d1, no d2
  CHECK(r.worst.rfind("d1(", 0) == 0);
  CHECK(contains(r.message, "d1(s=0.3): analytic"));
  CHECK(r.max_rel_error > 0.9e-2);
  const auto d2 = cpt::check_loss(WrongD2Loss{}, {0.3, 1.0, 4.0, 30.0});
  INFO(d2.message);
  CHECK_FALSE(d2.ok);
  CHECK(d2.worst.rfind("d2(", 0) == 0);
}

// ---------------------------------------------------------------- terms

TEMPLATE_TEST_CASE("check_term passes for ReprojectionTerm on the pinhole and radial-tangential cameras",
                   "[numeric_diff][term]", cp::HuberLoss, cp::CauchyLoss) {
  auto rng = cp_test::rng_for_test();
  const TestType loss = make_loss<TestType>();
  const auto pinhole = cp_test::linemod_camera();
  const auto radtan = radtan_camera();
  int checked = 0;
  for (int rep = 0; rep < 4; ++rep) {
    const cp_test::Scene scene = cp_test::random_scene(rng, 1, pinhole);
    const Eigen::Vector3d z = scene.points_obj[0];
    // Whitened residual norms in Huber's quadratic zone, its linear zone, and far out.
    for (double e : {0.0, 0.7, 3.0, 20.0}) {
      CAPTURE(rep, e);
      const Eigen::Matrix2d Sigma = random_covariance(rng);
      const auto t1 = make_term(pinhole, loss, z, Sigma);
      const Eigen::Vector2d x1 = at_whitened_distance(rng, pinhole(Eigen::Vector3d(scene.pose.transform(z))), Sigma, e);
      const auto r1 = cpt::check_term(t1, scene.pose, x1);
      INFO(r1.message);
      CHECK(r1.ok);
      CHECK(r1.checked == 1 + 6 + 21 + 12);
      const auto t2 = make_term(radtan, loss, z, Sigma);
      const Eigen::Vector2d x2 = at_whitened_distance(rng, radtan(Eigen::Vector3d(scene.pose.transform(z))), Sigma, e);
      const auto r2 = cpt::check_term(t2, scene.pose, x2);
      INFO(r2.message);
      CHECK(r2.ok);
      checked += r1.ok + r2.ok;
    }
  }
  CHECK(checked == 32);
}

TEST_CASE("check_term passes for the quadratic term at zero and nonzero residual", "[numeric_diff][term]") {
  auto rng = cp_test::rng_for_test();
  const auto cam = cp_test::linemod_camera();
  for (int rep = 0; rep < 4; ++rep) {
    const cp_test::Scene scene = cp_test::random_scene(rng, 1, cam);
    const Eigen::Matrix2d Sigma = random_covariance(rng);
    const auto term = make_term(cam, cp::QuadraticLoss{}, scene.points_obj[0], Sigma);
    for (double e : {0.0, 1.0}) {
      const auto r = cpt::check_term(term, scene.pose, at_whitened_distance(rng, scene.keypoints[0], Sigma, e));
      INFO(r.message);
      CHECK(r.ok);
    }
  }
}

TEST_CASE("check_term fails when the tolerance is absurdly tight", "[numeric_diff][term]") {
  auto rng = cp_test::rng_for_test();
  const auto cam = cp_test::linemod_camera();
  const cp_test::Scene scene = cp_test::random_scene(rng, 1, cam);
  const Eigen::Matrix2d Sigma = random_covariance(rng);
  const auto term = make_term(cam, cp::CauchyLoss(2.0), scene.points_obj[0], Sigma);
  const Eigen::Vector2d x = at_whitened_distance(rng, scene.keypoints[0], Sigma, 1.5);
  REQUIRE(cpt::check_term(term, scene.pose, x).ok);
  cpt::NumericDiffOptions tight;
  tight.relative_tolerance = 1e-15;
  tight.function_precision = 0.0;
  const auto r = cpt::check_term(term, scene.pose, x, tight);
  INFO(r.message);
  CHECK_FALSE(r.ok);
  CHECK(r.failed > 0);
  CHECK(contains(r.message, "outside tolerance"));
  CHECK(contains(r.message, "analytic"));
  CHECK(contains(r.message, "numeric"));
  CHECK_FALSE(contains(r.message, "not smooth"));  // no false kink diagnosis from rounding
}

TEST_CASE("check_term catches a term that freezes a weight and so loses a derivative", "[numeric_diff][term]") {
  auto rng = cp_test::rng_for_test();
  const auto cam = cp_test::linemod_camera();
  const cp_test::Scene scene = cp_test::random_scene(rng, 1, cam);
  const Eigen::Matrix2d Sigma = random_covariance(rng);
  FrozenWeightTerm term;
  term.inner = make_term(cam, cp::QuadraticLoss{}, scene.points_obj[0], Sigma);
  const auto r = cpt::check_term(term, scene.pose, at_whitened_distance(rng, scene.keypoints[0], Sigma, 1.5));
  INFO(r.message);
  CHECK_FALSE(r.ok);
  // The value is right (double and autodiff agree); the derivatives are not.
  CHECK_FALSE(contains(r.message, "value:"));
  CHECK(contains(r.message, "gradient("));
  CHECK_FALSE(contains(r.message, "not smooth"));
}

// ---------------------------------------------------------------- objectives

TEMPLATE_TEST_CASE("check_objective passes for the closed-form PinholeObjective, H_yx included", "[numeric_diff][objective]",
                   cp::QuadraticLoss, cp::HuberLoss, cp::CauchyLoss) {
  auto rng = cp_test::rng_for_test();
  const TestType loss = make_loss<TestType>();
  for (int rep = 0; rep < 3; ++rep) {
    const ObjectiveProblem pb = make_objective_problem(rng, cp_test::linemod_camera(), 0.1);
    const auto objective = pinhole_objective(pb, pb.keypoints, loss);
    const auto r = cpt::check_objective(objective, pb.pose);
    INFO(r.message);
    CHECK(r.ok);
    // Exact gradient and Hessian, then cost and gradient of both Gauss-Newton kinds.
    CHECK(r.checked == 6 + 21 + 2 * 7);
    const auto rk = cpt::check_objective_with_keypoints(
        [&](const std::vector<Eigen::Vector2d>& x) { return pinhole_objective(pb, x, loss); }, pb.keypoints, pb.pose);
    INFO(rk.message);
    CHECK(rk.ok);
    CHECK(rk.checked == 6 + 21 + 6 * 18 + 2 * (7 + 6 * 18));
  }
}

TEST_CASE("check_objective passes for the autodiff TermObjective on a radial-tangential camera", "[numeric_diff][objective]") {
  auto rng = cp_test::rng_for_test();
  const auto camera = radtan_camera();
  using Term = cp::ReprojectionTerm<cp::RadialTangentialCamera<double>, cp::CauchyLoss>;
  const ObjectiveProblem pb = make_objective_problem(rng, camera, 0.0);
  auto make = [&](const std::vector<Eigen::Vector2d>& x) {
    std::vector<Term> terms;
    for (std::size_t n = 0; n < x.size(); ++n) terms.push_back(make_term(camera, cp::CauchyLoss(2.0), pb.scene.points_obj[n], pb.W[n].inverse()));
    return cp::TermObjective<Term>(terms, x);
  };
  const auto r = cpt::check_objective(make(pb.keypoints), pb.pose);
  INFO(r.message);
  CHECK(r.ok);
  CHECK(r.checked == 6 + 21);  // no Gauss-Newton kinds
  const auto rk = cpt::check_objective_with_keypoints(make, pb.keypoints, pb.pose);
  INFO(rk.message);
  CHECK(rk.ok);
}

TEST_CASE("check_objective fails for a loss with a wrong d1 or d2 in the closed-form kernel", "[numeric_diff][objective]") {
  auto rng = cp_test::rng_for_test();
  const ObjectiveProblem pb = make_objective_problem(rng, cp_test::linemod_camera(), 0.0);
  // d1 enters the gradient (2 rho' g): named there.
  const auto d1 = cpt::check_objective(pinhole_objective(pb, pb.keypoints, WrongD1Loss{}), pb.pose);
  INFO(d1.message);
  CHECK_FALSE(d1.ok);
  CHECK(contains(d1.message, "gradient("));
  // d2 enters only the second derivatives (4 rho'' g g^T, -4 rho'' g w^T): the gradient passes.
  const auto d2 = cpt::check_objective(pinhole_objective(pb, pb.keypoints, WrongD2Loss{}), pb.pose);
  INFO(d2.message);
  CHECK_FALSE(d2.ok);
  CHECK(contains(d2.message, "H_yy("));
  CHECK_FALSE(contains(d2.message, "gradient("));
  const auto d2k = cpt::check_objective_with_keypoints(
      [&](const std::vector<Eigen::Vector2d>& x) { return pinhole_objective(pb, x, WrongD2Loss{}); }, pb.keypoints, pb.pose);
  INFO(d2k.message);
  CHECK_FALSE(d2k.ok);
  CHECK(contains(d2k.message, "H_yx("));
  // The same scene with the right loss passes: the failures are the loss's.
  const auto right = cpt::check_objective(pinhole_objective(pb, pb.keypoints, cp::CauchyLoss(2.0)), pb.pose);
  INFO(right.message);
  CHECK(right.ok);
}

// ---------------------------------------------------------------- parameterizations

TEMPLATE_TEST_CASE("check_parameterization passes at random and special rotations", "[numeric_diff][rotation]", cp::EulerZYX,
                   cp::Tangent, cp::AxisAngle) {
  auto rng = cp_test::rng_for_test();
  std::vector<Eigen::Matrix3d> rotations = {Eigen::Matrix3d::Identity(),
                                            cp::euler_zyx_to_matrix(Eigen::Vector3d(30.0, 89.0, -50.0)),
                                            cp::euler_zyx_to_matrix(Eigen::Vector3d(180.0, 10.0, 180.0)),
                                            cp::so3_exp(Eigen::Vector3d(Eigen::Vector3d(1.0, -2.0, 0.5).normalized() * 3.12))};
  for (int k = 0; k < 20; ++k) rotations.push_back(cp_test::random_rotation(rng));
  for (const Eigen::Matrix3d& R : rotations) {
    const auto r = cpt::check_parameterization<TestType>(R);
    INFO(r.message);
    CHECK(r.ok);
    CHECK(r.checked == 9 + 3 + (std::is_same<TestType, cp::Tangent>::value ? 3 : 9));
  }
}

TEST_CASE("check_parameterization fails for a transposed J_param_tangent and an inconsistent center",
          "[numeric_diff][rotation]") {
  auto rng = cp_test::rng_for_test();
  for (int k = 0; k < 5; ++k) {
    const Eigen::Matrix3d R = cp_test::random_rotation(rng);
    const auto r = cpt::check_parameterization<TransposedEulerZYX>(R);
    INFO(r.message);
    CHECK_FALSE(r.ok);
    CHECK(contains(r.message, "J_param_tangent("));
    CHECK_FALSE(contains(r.message, "d center"));  // the center is right
    const auto c = cpt::check_parameterization<OffsetCenterEulerZYX>(R);
    INFO(c.message);
    CHECK_FALSE(c.ok);
    CHECK(contains(c.message, "d center/d delta"));
    CHECK_FALSE(contains(c.message, "J_param_tangent("));
  }
}

TEST_CASE("check_parameterization refuses a rotation at the singularity", "[numeric_diff][rotation]") {
  const auto r = cpt::check_parameterization<cp::EulerZYX>(cp::euler_zyx_to_matrix(Eigen::Vector3d(20.0, 90.0, 0.0)));
  INFO(r.message);
  CHECK_FALSE(r.ok);
  CHECK(contains(r.message, "singularity"));
  CHECK(cpt::check_parameterization<cp::Tangent>(cp::euler_zyx_to_matrix(Eigen::Vector3d(20.0, 90.0, 0.0))).ok);
  CHECK_THROWS_AS(cpt::check_parameterization<cp::Tangent>(2.0 * Eigen::Matrix3d::Identity()), cp::invalid_argument);
}

// ---------------------------------------------------------------- scores

TEMPLATE_TEST_CASE("check_score passes for every score", "[numeric_diff][score]", cp::PaperDetScore, cp::ScaleNormalizedScore,
                   cp::MahalanobisScore, cp::EuclideanScore) {
  auto rng = cp_test::rng_for_test();
  std::normal_distribution<double> n01(0.0, 1.0);
  for (int k = 0; k < 10; ++k) {
    const cp::KeypointGaussian<double> p(Eigen::Vector2d(320.0 + 50.0 * n01(rng), 240.0 + 50.0 * n01(rng)),
                                         random_covariance(rng, 0.5 + 3.0 * std::abs(n01(rng))));
    const Eigen::Vector2d x = p.mean() + 4.0 * Eigen::Vector2d(n01(rng), n01(rng));
    const auto r = cpt::check_score<TestType>(p, x);
    INFO(r.message);
    CHECK(r.ok);
    CHECK(r.checked == 24);
    CHECK(r.max_rel_error < 1e-12);
  }
}

TEST_CASE("check_score fails for a region twice too large and for a region of the wrong shape", "[numeric_diff][score]") {
  auto rng = cp_test::rng_for_test();
  const cp::KeypointGaussian<double> p(Eigen::Vector2d(300.0, 200.0), random_covariance(rng));
  const Eigen::Vector2d x(303.0, 198.5);
  const auto doubled = cpt::check_score<DoubledEuclideanScore>(p, x);
  INFO(doubled.message);
  CHECK_FALSE(doubled.ok);
  CHECK(doubled.failed == 24);
  CHECK(contains(doubled.message, "contains(x)"));
  CHECK(contains(doubled.message, "larger than {score <= q}"));
  CHECK(std::abs(doubled.max_rel_error - 1.0) < 1e-9);  // extent 2
  // The equal-area ball of a Mahalanobis ellipse diag(4, 1) crosses it where cos^2 = a / (a + b)
  // = 2/3 (semi-axes a = 2, b = 1). A single x there cannot tell the shapes apart; the probes
  // around it can.
  const cp::KeypointGaussian<double> aligned(Eigen::Vector2d(300.0, 200.0), Eigen::Vector2d(4.0, 1.0).asDiagonal());
  const Eigen::Vector2d crossing = aligned.mean() + 3.0 * Eigen::Vector2d(std::sqrt(2.0 / 3.0), std::sqrt(1.0 / 3.0));
  cpt::ScoreCheckOptions only_x;
  only_x.probe_around = false;
  const auto blind = cpt::check_score<BallMahalanobisScore>(aligned, crossing, only_x);
  INFO(blind.message);
  CHECK(blind.ok);
  CHECK(blind.checked == 1);
  const auto ball = cpt::check_score<BallMahalanobisScore>(aligned, crossing);
  INFO(ball.message);
  CHECK_FALSE(ball.ok);
  CHECK(ball.failed > 0);
  CHECK(ball.failed < 24);  // x itself, and its scalings, still pass
  CHECK(cpt::check_score<cp::MahalanobisScore>(aligned, crossing).ok);
  // The mean itself has score 0: no boundary to test.
  CHECK_FALSE(cpt::check_score<cp::EuclideanScore>(p, p.mean()).ok);
}

// ---------------------------------------------------------------- estimator

namespace {

using HuberEstimator = cp::PoseEstimator<cp::PinholeObjective<cp::HuberLoss>, cp::EpnpInitializer>;

/// A random 9-point scene with anisotropic predictions and noise 1.5x the predicted covariance,
/// re-drawn until the solved residuals sit on both sides of the Huber kink and 0.05 (whitened)
/// away from it: there the solution is C^1 only.
struct EstimatorProblem {
  std::vector<Eigen::Vector3d> points;
  cp::KeypointPrediction<double> predictions;
};

EstimatorProblem make_estimator_problem(std::mt19937_64& rng, const cp::EstimatorOptions& options = {}) {
  const auto cam = cp_test::linemod_camera();
  std::normal_distribution<double> n01(0.0, 1.0);
  for (int attempt = 0; attempt < 200; ++attempt) {
    const cp_test::Scene scene = cp_test::random_scene(rng, 9, cam);
    EstimatorProblem pb;
    pb.points = scene.points_obj;
    for (int n = 0; n < 9; ++n) {
      const Eigen::Matrix2d Sigma = random_covariance(rng);
      const Eigen::Matrix2d L = Sigma.llt().matrixL();
      pb.predictions.emplace_back(Eigen::Vector2d(scene.keypoints[n] + 1.5 * L * Eigen::Vector2d(n01(rng), n01(rng))), Sigma);
    }
    HuberEstimator est(cp::PinholeObjective<cp::HuberLoss>(cam, pb.points, cp::HuberLoss(kHuberDelta)),
                       cp::EpnpInitializer(cam, pb.points), options);
    const auto& s = est.estimate(pb.predictions);
    if (!s.ok()) continue;
    int above = 0;
    bool near_kink = false;
    for (int n = 0; n < 9; ++n) {
      const Eigen::Vector2d r = cam(Eigen::Vector3d(s.pose().transform(pb.points[n]))) - pb.predictions[n].mean();
      const double e = std::sqrt(r.dot(pb.predictions[n].cov().inverse() * r));
      near_kink = near_kink || std::abs(e - kHuberDelta) < 0.05;
      above += e > kHuberDelta;
    }
    if (!near_kink && above > 0 && above < 9) return pb;
  }
  FAIL("could not draw an estimator problem with residuals away from the Huber kink");
  return {};
}

}  // namespace

TEST_CASE("check_estimator_jacobian passes for the Huber pinhole estimator and restores it", "[numeric_diff][estimator]") {
  auto rng = cp_test::rng_for_test();
  const auto cam = cp_test::linemod_camera();
  for (int rep = 0; rep < 3; ++rep) {
    const EstimatorProblem pb = make_estimator_problem(rng);
    HuberEstimator est(cp::PinholeObjective<cp::HuberLoss>(cam, pb.points, cp::HuberLoss(kHuberDelta)),
                       cp::EpnpInitializer(cam, pb.points));
    const cp::PoseSolution before = est.estimate(pb.predictions);
    REQUIRE(before.ok());
    const auto r = cpt::check_estimator_jacobian(est, pb.predictions);
    INFO(r.message);
    CHECK(r.ok);
    CHECK(r.checked == 6 * 18);
    // Restored: the options, and the solution of estimate(predictions), bit for bit.
    CHECK(est.options().refine.gradient_tolerance == cp::RefineOptions{}.gradient_tolerance);
    CHECK(est.solution().ok());
    CHECK(est.solution().pose().R == before.pose().R);
    CHECK(est.solution().pose().t == before.pose().t);
    CHECK(est.solution().J_pose_keypoints() == before.J_pose_keypoints());
  }
}

TEST_CASE("check_estimator_jacobian fails for a Gauss-Newton J, naming the entries", "[numeric_diff][estimator]") {
  auto rng = cp_test::rng_for_test();
  const auto cam = cp_test::linemod_camera();
  cp::EstimatorOptions gn;
  gn.hessian = cp::HessianKind::GaussNewton;
  const EstimatorProblem pb = make_estimator_problem(rng, gn);
  HuberEstimator exact(cp::PinholeObjective<cp::HuberLoss>(cam, pb.points, cp::HuberLoss(kHuberDelta)),
                       cp::EpnpInitializer(cam, pb.points));
  HuberEstimator approximate(cp::PinholeObjective<cp::HuberLoss>(cam, pb.points, cp::HuberLoss(kHuberDelta)),
                             cp::EpnpInitializer(cam, pb.points), gn);
  const auto good = cpt::check_estimator_jacobian(exact, pb.predictions);
  INFO(good.message);
  CHECK(good.ok);
  const auto bad = cpt::check_estimator_jacobian(approximate, pb.predictions);
  INFO(bad.message);
  CHECK_FALSE(bad.ok);
  CHECK(contains(bad.message, "J_pose_keypoints("));
  CHECK(approximate.options().hessian == cp::HessianKind::GaussNewton);  // options restored, not reset
}
