// Tests of rotation/euler_zyx.hpp, rotation/axis_angle.hpp and rotation/parameterization.hpp.
#include <cmath>
#include <limits>
#include <random>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <unsupported/Eigen/AutoDiff>

#include "conformal_pose/rotation/axis_angle.hpp"
#include "conformal_pose/rotation/euler_zyx.hpp"
#include "conformal_pose/rotation/parameterization.hpp"
#include "conformal_pose/rotation/so3.hpp"
#include "test_util.hpp"

namespace cp = conformal_pose;

namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kDeg = 180.0 / kPi;

template <class Scalar>
Eigen::Matrix<Scalar, 3, 1> v3(double a, double b, double c) {
  return Eigen::Matrix<Scalar, 3, 1>(Scalar(a), Scalar(b), Scalar(c));
}

Eigen::Matrix3d mat(double a, double b, double c, double d, double e, double f, double g, double h, double i) {
  Eigen::Matrix3d m;
  m << a, b, c, d, e, f, g, h, i;
  return m;
}

/// Rz(yaw) Ry(pitch) Rx(roll) built from Eigen's AngleAxis: an independent statement of the convention.
Eigen::Matrix3d eigen_zyx(double yaw_deg, double pitch_deg, double roll_deg) {
  return (Eigen::AngleAxisd(yaw_deg / kDeg, Eigen::Vector3d::UnitZ()) *
          Eigen::AngleAxisd(pitch_deg / kDeg, Eigen::Vector3d::UnitY()) *
          Eigen::AngleAxisd(roll_deg / kDeg, Eigen::Vector3d::UnitX()))
      .toRotationMatrix();
}

double uniform(std::mt19937_64& rng, double lo, double hi) { return std::uniform_real_distribution<double>(lo, hi)(rng); }

Eigen::Vector3d random_unit(std::mt19937_64& rng) {
  std::normal_distribution<double> n(0.0, 1.0);
  return Eigen::Vector3d(n(rng), n(rng), n(rng)).normalized();
}

/// Central differences of P::error(Exp(h e_i) R_hat, R_hat) w.r.t. delta in DEGREES, h in radians.
template <class P>
Eigen::Matrix3d numeric_J(const Eigen::Matrix3d& R_hat, double h) {
  Eigen::Matrix3d J;
  for (int i = 0; i < 3; ++i) {
    const Eigen::Vector3d e = Eigen::Vector3d::Unit(i) * h;
    const Eigen::Matrix3d Rp = cp::so3_exp(Eigen::Vector3d(e)) * R_hat;
    const Eigen::Matrix3d Rm = cp::so3_exp(Eigen::Vector3d(-e)) * R_hat;
    J.col(i) = (P::error(Rp, R_hat) - P::error(Rm, R_hat)) / (2.0 * h * kDeg);
  }
  return J;
}

/// d P::error(Exp(delta) R_hat, R_hat) / d delta_deg at 0 by forward-mode autodiff.
template <class P>
Eigen::Matrix3d autodiff_J(const Eigen::Matrix3d& R_hat) {
  using AD = Eigen::AutoDiffScalar<Eigen::Vector3d>;
  Eigen::Matrix<AD, 3, 1> delta;
  for (int i = 0; i < 3; ++i) delta(i) = AD(0.0, 3, i);
  const Eigen::Matrix<AD, 3, 3> Rh = R_hat.cast<AD>();
  const Eigen::Matrix<AD, 3, 3> R = cp::so3_exp(delta) * Rh;
  const Eigen::Matrix<AD, 3, 1> e = P::error(R, Rh);
  Eigen::Matrix3d J;
  for (int i = 0; i < 3; ++i) J.row(i) = e(i).derivatives().transpose() / kDeg;
  return J;
}

}  // namespace

// ---------------------------------------------------------------- wrap_degrees / euler_zyx

TEMPLATE_TEST_CASE("wrap_degrees maps into (-180, 180), 180 included", "[rotation][euler]", double, float) {
  using S = TestType;
  CHECK(cp::wrap_degrees(S(180)) == S(180));
  CHECK(cp::wrap_degrees(S(-180)) == S(180));
  CHECK(cp::wrap_degrees(S(540)) == S(180));
  CHECK(cp::wrap_degrees(S(-540)) == S(180));
  CHECK(cp::wrap_degrees(S(360)) == S(0));
  CHECK(cp::wrap_degrees(S(190)) == S(-170));
  CHECK(cp::wrap_degrees(S(-190)) == S(170));
  CHECK(cp::wrap_degrees(S(359)) == S(-1));
  CHECK(cp::wrap_degrees(S(720.5)) == S(0.5));
  CHECK(cp::wrap_degrees(S(-1e4)) == S(80));  // -10000 + 28 * 360
  // In range: returned bit-exact.
  const S in_range[] = {S(0), S(-0.25), S(179.999), S(-179.999), S(1e-30)};
  for (S a : in_range) CHECK(cp::wrap_degrees(a) == a);
  CHECK(std::isnan(cp::wrap_degrees(std::numeric_limits<S>::quiet_NaN())));
  CHECK(std::isnan(cp::wrap_degrees(std::numeric_limits<S>::infinity())));

  auto rng = cp_test::rng_for_test();
  for (int k = 0; k < 200; ++k) {
    const double a = uniform(rng, -2000.0, 2000.0);
    const S w = cp::wrap_degrees(S(a));
    CHECK(w > S(-180));
    CHECK(w <= S(180));
    const double turns = (a - double(w)) / 360.0;  // an integer number of turns
    CHECK(std::abs(turns - std::round(turns)) < (std::is_same<S, float>::value ? 1e-6 : 1e-13));
  }
}

TEST_CASE("euler_zyx_to_matrix is Rz(yaw) Ry(pitch) Rx(roll)", "[rotation][euler]") {
  auto rng = cp_test::rng_for_test();
  for (int k = 0; k < 100; ++k) {
    const double y = uniform(rng, -400, 400), p = uniform(rng, -200, 200), r = uniform(rng, -400, 400);
    const Eigen::Matrix3d R = cp::euler_zyx_to_matrix(Eigen::Vector3d(y, p, r));
    CHECK(cp_test::max_abs_diff(R, eigen_zyx(y, p, r)) < 1e-14);
  }
}

// Reference values of scipy's Rotation.from_matrix(M).as_euler('ZYX', degrees=True), derived by hand
// from R = Rz(yaw) Ry(pitch) Rx(roll) (the gimbal cases follow scipy's "third angle = 0" rule).
TEST_CASE("matrix_to_euler_zyx reproduces scipy's as_euler('ZYX') on hand-derived cases", "[rotation][euler]") {
  const double h = std::sqrt(0.5), s3 = std::sqrt(3.0) / 2.0;
  struct Case {
    const char* what;
    Eigen::Matrix3d R;
    Eigen::Vector3d ypr;
  };
  const Case cases[] = {
      {"identity", Eigen::Matrix3d::Identity(), {0, 0, 0}},
      {"Rz(90)", mat(0, -1, 0, 1, 0, 0, 0, 0, 1), {90, 0, 0}},
      {"Rx(90)", mat(1, 0, 0, 0, 0, -1, 0, 1, 0), {0, 0, 90}},
      {"Rz(90) Rx(90)", mat(0, 0, 1, 1, 0, 0, 0, 1, 0), {90, 0, 90}},
      {"Rz(90) Ry(45)", mat(0, -1, 0, h, 0, h, -h, 0, h), {90, 45, 0}},
      {"Rz(180): yaw is +180, not -180", mat(-1, 0, 0, 0, -1, 0, 0, 0, 1), {180, 0, 0}},
      {"Rx(180): roll is +180", mat(1, 0, 0, 0, -1, 0, 0, 0, -1), {0, 0, 180}},
      {"Ry(180) = Rz(180) Rx(180)", mat(-1, 0, 0, 0, 1, 0, 0, 0, -1), {180, 0, 180}},
      {"Ry(120) = Rz(180) Ry(60) Rx(180)", mat(-0.5, 0, s3, 0, 1, 0, -s3, 0, -0.5), {180, 60, 180}},
      {"Ry(90), gimbal lock", mat(0, 0, 1, 0, 1, 0, -1, 0, 0), {0, 90, 0}},
      {"Ry(-90), gimbal lock", mat(0, 0, -1, 0, 1, 0, 1, 0, 0), {0, -90, 0}},
      {"Rz(90) Ry(90), gimbal lock", mat(0, -1, 0, 0, 0, 1, -1, 0, 0), {90, 90, 0}},
      {"Rz(90) Ry(-90), gimbal lock", mat(0, -1, 0, 0, 0, -1, 1, 0, 0), {90, -90, 0}},
  };
  for (const Case& c : cases) {
    INFO(c.what);
    const Eigen::Vector3d got = cp::matrix_to_euler_zyx(c.R);
    INFO("got " << got.transpose());
    CHECK(cp_test::max_abs_diff(got, c.ypr) < 1e-12);
    CHECK(cp_test::max_abs_diff(cp::euler_zyx_to_matrix(got), c.R) < 1e-15);
  }
  // Gimbal lock through euler_zyx_to_matrix: only yaw - roll (pitch +90) or yaw + roll (pitch -90) survive.
  CHECK(cp_test::max_abs_diff(cp::matrix_to_euler_zyx(cp::euler_zyx_to_matrix(Eigen::Vector3d(0, 90, -90))),
                              Eigen::Vector3d(90, 90, 0)) < 1e-12);
  CHECK(cp_test::max_abs_diff(cp::matrix_to_euler_zyx(cp::euler_zyx_to_matrix(Eigen::Vector3d(37, 90, 12))),
                              Eigen::Vector3d(25, 90, 0)) < 1e-12);
  CHECK(cp_test::max_abs_diff(cp::matrix_to_euler_zyx(cp::euler_zyx_to_matrix(Eigen::Vector3d(37, -90, 12))),
                              Eigen::Vector3d(49, -90, 0)) < 1e-12);
  // Near the lock scipy applies the same rule (|pitch - 90| < 1e-7 rad): at cos(pitch) = 1.7e-8 the
  // roll is folded into yaw; at cos(pitch) = 1.7e-5 (outside) all three come back.
  {
    const Eigen::Vector3d in_lock = cp::matrix_to_euler_zyx(cp::euler_zyx_to_matrix(Eigen::Vector3d(37, 90 - 1e-6, 12)));
    CHECK(in_lock(2) == 0.0);
    CHECK(std::abs(in_lock(0) - 25.0) < 1e-10);  // R(0,1), R(1,1) give yaw - roll up to O(cos^2 pitch)
    CHECK(std::abs(in_lock(1) - (90 - 1e-6)) < 1e-10);
    const Eigen::Vector3d outside = cp::matrix_to_euler_zyx(cp::euler_zyx_to_matrix(Eigen::Vector3d(37, 90 - 1e-3, 12)));
    CHECK(cp_test::max_abs_diff(outside, Eigen::Vector3d(37, 90 - 1e-3, 12)) < 1e-8);  // ~eps / cos(pitch) rad
  }
  // Out-of-range input angles come back in scipy's ranges.
  CHECK(cp_test::max_abs_diff(cp::matrix_to_euler_zyx(cp::euler_zyx_to_matrix(Eigen::Vector3d(0, 120, 0))),
                              Eigen::Vector3d(180, 60, 180)) < 1e-12);
  CHECK(cp_test::max_abs_diff(cp::matrix_to_euler_zyx(cp::euler_zyx_to_matrix(Eigen::Vector3d(200, 10, -270))),
                              Eigen::Vector3d(-160, 10, 90)) < 1e-12);
}

TEMPLATE_TEST_CASE("Euler ZYX round trips", "[rotation][euler]", double, float) {
  using S = TestType;
  using M3 = Eigen::Matrix<S, 3, 3>;
  using V3 = Eigen::Matrix<S, 3, 1>;
  const bool is_float = std::is_same<S, float>::value;
  // Angle error ~ eps / cos(pitch): the pitch bound keeps that bounded (1/cos 89 = 57, 1/cos 80 = 5.8).
  const double pitch_max = is_float ? 80.0 : 89.0;
  const double angle_tol = is_float ? 2e-4 : 1e-11;  // degrees; expected ~eps/cos(pitch_max) rad
  const double matrix_tol = is_float ? 1e-6 : 1e-14;
  auto rng = cp_test::rng_for_test();
  for (int k = 0; k < 500; ++k) {
    const V3 v = v3<S>(uniform(rng, -180, 180), uniform(rng, -pitch_max, pitch_max), uniform(rng, -180, 180));
    const V3 back = cp::matrix_to_euler_zyx(M3(cp::euler_zyx_to_matrix(v)));
    // Compare modulo the wrap: a yaw of -179.9999 may legitimately come back as 180.
    CHECK(cp::euler_zyx_difference(back, v).cwiseAbs().maxCoeff() < S(angle_tol));
    CHECK(back(0) > S(-180));
    CHECK(back(0) <= S(180));
    CHECK(back(2) > S(-180));
    CHECK(back(2) <= S(180));
  }
  // Matrix -> Euler -> matrix, everywhere including at and near the lock, where the angles are
  // ill-conditioned but the rotation is not.
  for (int k = 0; k < 500; ++k) {
    Eigen::Matrix3d Rd = cp_test::random_rotation(rng);
    if (k % 5 == 0) {
      const double near[] = {90.0, -90.0, 90.0 - 1e-7, -90.0 + 1e-5, 89.9999, -89.99};
      Rd = eigen_zyx(uniform(rng, -180, 180), near[(k / 5) % 6], uniform(rng, -180, 180));
    }
    const M3 R = Rd.cast<S>();
    const V3 v = cp::matrix_to_euler_zyx(R);
    CHECK(std::abs(double(v(1))) <= 90.0);
    // Inside the lock (|cos pitch| < 1e-7) roll = 0 by design (scipy's rule): the yaw that absorbs
    // it is exact for the cos-free entries, while the four cos(pitch)-sized entries may then be off
    // by up to 2 |cos pitch|.
    const double cp_abs = std::hypot(Rd(0, 0), Rd(1, 0));
    CHECK(cp_test::max_abs_diff(M3(cp::euler_zyx_to_matrix(v)), R) <
          matrix_tol + (cp_abs < 1e-7 ? 2.0 * cp_abs : 0.0));
  }
}

TEST_CASE("euler_zyx_difference wraps each component", "[rotation][euler]") {
  CHECK(cp_test::max_abs_diff(cp::euler_zyx_difference(Eigen::Vector3d(179, 10, -179), Eigen::Vector3d(-179, 20, 179)),
                              Eigen::Vector3d(-2, -10, 2)) < 1e-12);
  CHECK(cp_test::max_abs_diff(cp::euler_zyx_difference(Eigen::Vector3d(90, 0, 0), Eigen::Vector3d(-90, 0, 0)),
                              Eigen::Vector3d(180, 0, 0)) < 1e-12);
  CHECK(cp_test::max_abs_diff(cp::euler_zyx_difference(Eigen::Vector3d(-90, 0, 0), Eigen::Vector3d(90, 0, 0)),
                              Eigen::Vector3d(180, 0, 0)) < 1e-12);
}

// ---------------------------------------------------------------- axis-angle

TEST_CASE("axis-angle rotation vectors in degrees", "[rotation][axis-angle]") {
  CHECK(cp_test::max_abs_diff(cp::matrix_to_axis_angle(mat(0, -1, 0, 1, 0, 0, 0, 0, 1)), Eigen::Vector3d(0, 0, 90)) <
        1e-12);
  CHECK(cp_test::max_abs_diff(cp::axis_angle_to_matrix(Eigen::Vector3d(90, 0, 0)), mat(1, 0, 0, 0, 0, -1, 0, 1, 0)) <
        1e-15);
  // 180 degrees: either sign is the same rotation.
  const Eigen::Vector3d w180 = cp::matrix_to_axis_angle(mat(1, 0, 0, 0, -1, 0, 0, 0, -1));
  CHECK(std::abs(std::abs(w180(0)) - 180.0) < 1e-12);
  CHECK(w180.tail<2>().norm() < 1e-12);

  auto rng = cp_test::rng_for_test();
  for (int k = 0; k < 300; ++k) {
    const Eigen::Vector3d axis = random_unit(rng);
    const double th = k < 20 ? std::pow(10.0, -uniform(rng, 3, 9)) : uniform(rng, 0, 179.9);
    const Eigen::Vector3d w = th * axis;
    const Eigen::Matrix3d R = cp::axis_angle_to_matrix(w);
    CHECK(cp_test::max_abs_diff(R, Eigen::AngleAxisd(th / kDeg, axis).toRotationMatrix()) < 1e-14);
    CHECK(cp_test::max_abs_diff(cp::matrix_to_axis_angle(R), w) < 1e-10);
  }
}

// ---------------------------------------------------------------- parameterizations

struct MissingJacobian {
  static constexpr const char* name = "missing-jacobian";
  template <class Scalar>
  static Eigen::Matrix<Scalar, 3, 1> center(const Eigen::Matrix<Scalar, 3, 3>&);
  template <class Scalar>
  static Eigen::Matrix<Scalar, 3, 1> error(const Eigen::Matrix<Scalar, 3, 3>&, const Eigen::Matrix<Scalar, 3, 3>&);
  template <class Scalar>
  static Scalar singularity_margin_deg(const Eigen::Matrix<Scalar, 3, 3>&);
};
struct WrongJacobianShape : MissingJacobian {
  template <class Scalar>
  static Eigen::Matrix<Scalar, 3, 1> J_param_tangent(const Eigen::Matrix<Scalar, 3, 3>&);
};
struct NoName {
  template <class Scalar>
  static Eigen::Matrix<Scalar, 3, 1> center(const Eigen::Matrix<Scalar, 3, 3>&);
  template <class Scalar>
  static Eigen::Matrix<Scalar, 3, 1> error(const Eigen::Matrix<Scalar, 3, 3>&, const Eigen::Matrix<Scalar, 3, 3>&);
  template <class Scalar>
  static Eigen::Matrix<Scalar, 3, 3> J_param_tangent(const Eigen::Matrix<Scalar, 3, 3>&);
  template <class Scalar>
  static Scalar singularity_margin_deg(const Eigen::Matrix<Scalar, 3, 3>&);
};

CONFORMAL_POSE_CHECK_ROTATION_PARAMETERIZATION(cp::EulerZYX);
CONFORMAL_POSE_CHECK_ROTATION_PARAMETERIZATION(cp::Tangent);
CONFORMAL_POSE_CHECK_ROTATION_PARAMETERIZATION(cp::AxisAngle);

TEST_CASE("rotation parameterization detector trait", "[rotation][parameterization]") {
  CHECK(cp::is_rotation_parameterization_v<cp::EulerZYX>);
  CHECK(cp::is_rotation_parameterization_v<cp::Tangent>);
  CHECK(cp::is_rotation_parameterization_v<cp::AxisAngle>);
  CHECK_FALSE(cp::is_rotation_parameterization_v<MissingJacobian>);
  CHECK_FALSE(cp::detail::has_parameterization_jacobian<MissingJacobian>::value);
  CHECK(cp::detail::has_parameterization_margin<MissingJacobian>::value);
  CHECK_FALSE(cp::is_rotation_parameterization_v<WrongJacobianShape>);
  CHECK_FALSE(cp::is_rotation_parameterization_v<NoName>);
  CHECK_FALSE(cp::detail::has_parameterization_name<NoName>::value);
  CHECK_FALSE(cp::is_rotation_parameterization_v<int>);
  CHECK(std::string(cp::EulerZYX::name) == "euler-zyx");
  CHECK(std::string(cp::Tangent::name) == "tangent");
  CHECK(std::string(cp::AxisAngle::name) == "axis-angle");
}

TEST_CASE("center and error at the estimate", "[rotation][parameterization]") {
  auto rng = cp_test::rng_for_test();
  for (int k = 0; k < 50; ++k) {
    const Eigen::Matrix3d R = cp_test::random_rotation(rng);
    // Independent references, written out from the conventions (not the library's functions):
    // scipy Rotation.as_euler('ZYX', degrees=True) for R = Rz(yaw) Ry(pitch) Rx(roll) away from
    // pitch +-90: yaw = atan2(R10, R00), pitch = -asin(R20), roll = atan2(R21, R22); and the
    // rotation vector (degrees) angle * axis with cos(angle) = (tr R - 1) / 2 and
    // axis = (R21 - R12, R02 - R20, R10 - R01) / (2 sin(angle)), away from angle 0 and 180.
    const Eigen::Vector3d euler_ref(kDeg * std::atan2(R(1, 0), R(0, 0)), -kDeg * std::asin(R(2, 0)),
                                    kDeg * std::atan2(R(2, 1), R(2, 2)));
    const double angle = std::acos(std::max(-1.0, std::min(1.0, 0.5 * (R.trace() - 1.0))));
    const Eigen::Vector3d axis =
        Eigen::Vector3d(R(2, 1) - R(1, 2), R(0, 2) - R(2, 0), R(1, 0) - R(0, 1)) / (2.0 * std::sin(angle));
    CAPTURE(k, angle * kDeg, euler_ref.transpose());
    if (std::abs(R(2, 0)) < 0.99) CHECK(cp_test::max_abs_diff(cp::EulerZYX::center(R), euler_ref) < 1e-9);
    if (angle > 0.05 && angle < kPi - 0.05) CHECK(cp_test::max_abs_diff(cp::AxisAngle::center(R), Eigen::Vector3d(kDeg * angle * axis)) < 1e-9);
    CHECK(cp::Tangent::center(R) == Eigen::Vector3d::Zero());
    // error(Exp(d) R, R) consistency: the Tangent error is d in degrees; the Euler and axis-angle
    // errors equal the difference of the reference coordinates of Exp(d) R and R.
    std::uniform_real_distribution<double> ud(-0.2, 0.2);
    const Eigen::Vector3d d(ud(rng), ud(rng), ud(rng));
    const Eigen::Matrix3d Rd = cp::so3_exp(d) * R;
    CHECK(cp_test::max_abs_diff(cp::Tangent::error(Rd, R), Eigen::Vector3d(kDeg * d)) < 1e-9);
    const Eigen::Vector3d euler_d(kDeg * std::atan2(Rd(1, 0), Rd(0, 0)), -kDeg * std::asin(Rd(2, 0)),
                                  kDeg * std::atan2(Rd(2, 1), Rd(2, 2)));
    if (std::abs(R(2, 0)) < 0.99 && std::abs(Rd(2, 0)) < 0.99) {
      Eigen::Vector3d diff = euler_d - euler_ref;
      for (int i = 0; i < 3; ++i) diff(i) -= 360.0 * std::round(diff(i) / 360.0);  // wrapped
      CHECK(cp_test::max_abs_diff(cp::EulerZYX::error(Rd, R), diff) < 1e-8);
    }
    CHECK(cp::EulerZYX::error(R, R).norm() == 0.0);
    CHECK(cp::AxisAngle::error(R, R).norm() == 0.0);
    CHECK(cp::Tangent::error(R, R).norm() < 1e-12);
  }
  // Tangent error is the left increment itself.
  const Eigen::Matrix3d R_hat = cp_test::random_rotation(rng);
  const Eigen::Vector3d d_deg(3, -40, 25);
  CHECK(cp_test::max_abs_diff(cp::Tangent::error(Eigen::Matrix3d(cp::axis_angle_to_matrix(d_deg) * R_hat), R_hat),
                              d_deg) < 1e-10);
  // Euler error is wrapped: yaw 179 vs -179 is 2 degrees apart, not 358.
  CHECK(cp_test::max_abs_diff(cp::EulerZYX::error(cp::euler_zyx_to_matrix(Eigen::Vector3d(-179, 5, 0)),
                                                  cp::euler_zyx_to_matrix(Eigen::Vector3d(179, 5, 0))),
                              Eigen::Vector3d(2, 0, 0)) < 1e-10);
}

TEMPLATE_TEST_CASE("J_param_tangent matches central differences and autodiff of error", "[rotation][parameterization]",
                   cp::EulerZYX, cp::Tangent, cp::AxisAngle) {
  using P = TestType;
  auto rng = cp_test::rng_for_test();
  int tested = 0;
  while (tested < 200) {
    const Eigen::Matrix3d R_hat = cp_test::random_rotation(rng);
    // Away from the chart's singularity; the step h (rad) must stay well inside the margin.
    if (P::singularity_margin_deg(R_hat) < 10.0) continue;
    ++tested;
    const Eigen::Matrix3d J = P::J_param_tangent(R_hat);
    // Truncation ~ h^2/6 |f'''| (f''' ~ 1/cos^3(pitch) < 200 for Euler here), round-off
    // ~ eps 180 / h: about 1e-9 at h = 1e-5, far below the tolerance and far above nothing.
    const Eigen::Matrix3d Jn = numeric_J<P>(R_hat, 1e-5);
    INFO("J =\n" << J << "\nnumeric =\n" << Jn);
    CHECK(cp_test::near(J, Jn, 1e-7));
    CHECK(cp_test::near(J, autodiff_J<P>(R_hat), 1e-12));
  }
}

// so3_log's small-angle branch must not differentiate sqrt(|v|^2) at v = 0 (the identity), or the
// Tangent error could not be autodiffed at the estimate.
TEST_CASE("Tangent::error is autodiff-able at the estimate", "[rotation][parameterization]") {
  auto rng = cp_test::rng_for_test();
  const Eigen::Matrix3d R_hat = cp_test::random_rotation(rng);
  const Eigen::Matrix3d J = autodiff_J<cp::Tangent>(R_hat);
  INFO("autodiff J =\n" << J);
  CHECK(cp_test::near(J, Eigen::Matrix3d::Identity(), 1e-12));
}

TEST_CASE("Euler ZYX near the gimbal lock: margin and 1/cos(pitch) growth", "[rotation][parameterization]") {
  auto rng = cp_test::rng_for_test();
  const double pitches[] = {89.0, -89.0, 89.5, -89.9, 89.999, -89.99999};
  for (double p : pitches) {
    const double yaw = uniform(rng, -180, 180), roll = uniform(rng, -180, 180);
    const Eigen::Matrix3d R_hat = eigen_zyx(yaw, p, roll);
    INFO("pitch " << p);
    const double margin = cp::EulerZYX::singularity_margin_deg(R_hat);
    CHECK(std::abs(margin - (90.0 - std::abs(p))) < 1e-9);
    const Eigen::Matrix3d J = cp::EulerZYX::J_param_tangent(R_hat);
    const double c = std::cos(p / kDeg);
    // Rows: yaw = (tan p cy, tan p sy, 1), pitch = (-sy, cy, 0), roll = (cy, sy, 0) / cos p.
    // cos p is read off R_hat entries with absolute error ~eps: relative error ~eps / cos p.
    const double rel_tol = 50.0 * std::numeric_limits<double>::epsilon() / c;
    CHECK(std::abs(J.row(2).norm() * c - 1.0) < rel_tol);
    CHECK(std::abs(J.row(0).norm() - std::sqrt(1.0 + std::tan(p / kDeg) * std::tan(p / kDeg))) <
          rel_tol * J.row(0).norm());
    CHECK(std::abs(J.row(1).norm() - 1.0) < 1e-12);
    if (std::abs(p) <= 89.5) {
      // Still the derivative, with a step well inside the margin (h = 1e-7 rad = 6e-6 deg).
      CHECK(cp_test::near(J, numeric_J<cp::EulerZYX>(R_hat, 1e-7), 1e-6));
    }
  }
  CHECK(cp::EulerZYX::singularity_margin_deg(eigen_zyx(20, 90, 0)) < 1e-12);
  CHECK(std::abs(cp::EulerZYX::singularity_margin_deg(Eigen::Matrix3d(Eigen::Matrix3d::Identity())) - 90.0) < 1e-12);
  CHECK(std::abs(cp::EulerZYX::singularity_margin_deg(eigen_zyx(10, -30, 70)) - 60.0) < 1e-12);
  CHECK(cp::Tangent::singularity_margin_deg(eigen_zyx(20, 90, 0)) == std::numeric_limits<double>::infinity());
}

TEST_CASE("AxisAngle near 0 and near 180 degrees", "[rotation][parameterization]") {
  auto rng = cp_test::rng_for_test();
  // Small angles: the series branch (th^2 < 1e-4) and just above it; J -> I at 0.
  CHECK(cp_test::near(cp::AxisAngle::J_param_tangent(Eigen::Matrix3d(Eigen::Matrix3d::Identity())), Eigen::Matrix3d::Identity(), 1e-15));
  const Eigen::Vector3d axis = random_unit(rng);
  const double ths[] = {1e-9, 1e-4, 0.5e-2, 0.99999e-2, 1.00001e-2, 2e-2};  // radians
  for (double th : ths) {
    INFO("theta " << th);
    const Eigen::Matrix3d R_hat = cp::so3_exp(Eigen::Vector3d(th * axis));
    CHECK(cp_test::near(cp::AxisAngle::J_param_tangent(R_hat), numeric_J<cp::AxisAngle>(R_hat, 1e-6), 1e-8));
    CHECK(std::abs(cp::AxisAngle::singularity_margin_deg(R_hat) - (180.0 - th * kDeg)) < 1e-9);
  }
  // The two branches of c(th) agree at the switch th^2 = 1e-4: read c back from J = I - W/2 + c W^2
  // on both sides (dc/dth = th/360 moves it by only 3e-14 between the two points). A wrong th^2
  // coefficient in the series would jump by ~1e-4 |delta coefficient| ~ 1e-6 relative.
  auto c_of = [](double th, const Eigen::Vector3d& a) {
    const Eigen::Vector3d w = th * a;
    const Eigen::Matrix3d W = cp::hat(w), W2 = W * W;
    const Eigen::Matrix3d J = cp::AxisAngle::J_param_tangent(Eigen::Matrix3d(cp::so3_exp(w)));
    return (J - Eigen::Matrix3d::Identity() + 0.5 * W).cwiseProduct(W2).sum() / W2.squaredNorm();
  };
  const double c_below = c_of(0.01 * (1 - 1e-9), axis), c_above = c_of(0.01 * (1 + 1e-9), axis);
  INFO("c below " << c_below << ", above " << c_above);
  CHECK(std::abs(c_below - 1.0 / 12.0) < 1e-4);  // it is c: 1/12 + th^2/720 = 0.0833335
  CHECK(std::abs(c_above - c_below) < 1e-9 / 12.0);

  // Near 180: J stays finite (the inverse left Jacobian is singular only at 360), the margin goes
  // to 0, and error() stays continuous across Log's cut, so J remains its derivative even when
  // the finite-difference steps land on opposite sides of the cut.
  const double margins[] = {1.0, 1e-2, 1e-4, 0.0};  // degrees; the steps below are 5.7e-3 deg
  for (double m : margins) {
    INFO("margin " << m);
    const Eigen::Matrix3d R_hat = cp::axis_angle_to_matrix(Eigen::Vector3d((180.0 - m) * axis));
    CHECK(std::abs(cp::AxisAngle::singularity_margin_deg(R_hat) - m) < 1e-9);
    const Eigen::Matrix3d J = cp::AxisAngle::J_param_tangent(R_hat);
    CHECK(J.allFinite());
    CHECK(cp_test::near(J, numeric_J<cp::AxisAngle>(R_hat, 1e-4), 1e-6));
  }
  // What the branch choice prevents: a plain difference across the cut is ~360 deg.
  const Eigen::Matrix3d R_hat = cp::axis_angle_to_matrix(Eigen::Vector3d(179.9 * axis));
  const Eigen::Matrix3d R = cp::axis_angle_to_matrix(Eigen::Vector3d(-179.9 * axis));  // 0.2 deg away
  CHECK((cp::matrix_to_axis_angle(R) - cp::matrix_to_axis_angle(R_hat)).norm() > 359.0);
  CHECK(cp_test::max_abs_diff(cp::AxisAngle::error(R, R_hat), Eigen::Vector3d(0.2 * axis)) < 1e-9);
}

TEMPLATE_TEST_CASE("every parameterization member passes an autodiff scalar and keeps the double values",
                   "[rotation][parameterization]", cp::EulerZYX, cp::Tangent, cp::AxisAngle) {
  using P = TestType;
  using AD = Eigen::AutoDiffScalar<Eigen::Vector3d>;
  const Eigen::Matrix3d R_hat = cp::euler_zyx_to_matrix(Eigen::Vector3d(40, -25, 130));
  const Eigen::Matrix3d R = cp::so3_exp(Eigen::Vector3d(0.1, -0.05, 0.2)) * R_hat;
  const Eigen::Matrix<AD, 3, 3> Ra = R.cast<AD>(), Ra_hat = R_hat.cast<AD>();
  const Eigen::Matrix<AD, 3, 1> c = P::center(Ra_hat);
  const Eigen::Matrix<AD, 3, 1> e = P::error(Ra, Ra_hat);
  const Eigen::Matrix<AD, 3, 3> J = P::J_param_tangent(Ra_hat);
  const AD m = P::singularity_margin_deg(Ra_hat);
  for (int i = 0; i < 3; ++i) {
    CHECK(c(i).value() == P::center(R_hat)(i));
    CHECK(std::abs(e(i).value() - P::error(R, R_hat)(i)) < 1e-12);
    for (int j = 0; j < 3; ++j) CHECK(std::abs(J(i, j).value() - P::J_param_tangent(R_hat)(i, j)) < 1e-14);
  }
  CHECK(m.value() == P::singularity_margin_deg(R_hat));
  // Euler wrap and angle conversions also pass autodiff (derivative 1 through wrap_degrees).
  AD a(190.0, 3, 0);
  const AD w = cp::wrap_degrees(a);
  CHECK(w.value() == -170.0);
  CHECK(w.derivatives() == Eigen::Vector3d::UnitX());
}

TEST_CASE("parameterizations in float agree with double", "[rotation][parameterization]") {
  using S = float;
  using M3 = Eigen::Matrix<S, 3, 3>;
  auto rng = cp_test::rng_for_test();
  int tested = 0;
  while (tested < 100) {
    const Eigen::Matrix3d R = cp_test::random_rotation(rng);
    // float Log loses digits near 180 (axis from a small skew part): stay 10 deg inside both charts.
    if (cp::EulerZYX::singularity_margin_deg(R) < 10.0 || cp::AxisAngle::singularity_margin_deg(R) < 10.0) continue;
    ++tested;
    const M3 Rf = R.cast<S>();
    // Relative error ~ eps_f (1e-7) times the chart's conditioning (1/cos^2 80 = 33 for Euler).
    CHECK(cp_test::near(cp::EulerZYX::J_param_tangent(Rf).template cast<double>(), cp::EulerZYX::J_param_tangent(R), 2e-5));
    CHECK(cp_test::near(cp::AxisAngle::J_param_tangent(Rf).template cast<double>(), cp::AxisAngle::J_param_tangent(R), 2e-5));
    CHECK(cp_test::near(cp::EulerZYX::center(Rf).template cast<double>(), cp::EulerZYX::center(R), 2e-5));
    CHECK(std::abs(double(cp::EulerZYX::singularity_margin_deg(Rf)) - cp::EulerZYX::singularity_margin_deg(R)) < 1e-3);
  }
}
