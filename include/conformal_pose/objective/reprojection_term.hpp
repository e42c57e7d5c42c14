/// @file
/// The PnP objective O(y; x) = sum_n rho(r_n^T W_n r_n), r_n = pi(R z_n + t) - x_n (docs/design.md 2.6,
/// the paper's supplementary "Single-shot PnP" eq. weighted Huber), written as per-correspondence
/// terms so that every derivative is taken one term at a time.
///
/// Objective-term contract (what objective/term_objective.hpp differentiates):
/// \code
///   struct MyTerm {
///     // cost of one correspondence for pose (R, t) and keypoint x (pixels)
///     template <class T>
///     T operator()(const Eigen::Matrix<T,3,3>& R, const Eigen::Matrix<T,3,1>& t,
///                  const Eigen::Matrix<T,2,1>& x) const;
///     Eigen::Matrix2d W;  // optional: the estimator sets it to the prediction's Sigma^-1
///   };
/// \endcode
/// R is handed in as (I + [d]x + 1/2 [d]x^2) R_hat with d the (autodiff) tangent increment: it is
/// orthogonal to second order, which is all the first and second derivatives at d = 0 need. A term
/// must therefore not rely on R being exactly orthogonal (no R^T as R^-1 tricks). Speed: multiply
/// by plain constants with times_constant(x, c) (core/scalar.hpp) and divide as 1.0 / x; under
/// nested autodiff `x * T(c)` pays a full product rule for c (bench_ift measures both).
/// check_term (testing/numeric_diff.hpp) checks a term's derivatives against central differences.
///
/// Read next: `conformal_pose/objective/term_objective.hpp` (turns terms into a PoseObjective),
/// `conformal_pose/objective/losses.hpp` (the rho that a term applies).
#pragma once

#include <type_traits>
#include <utility>

#include <Eigen/Core>

#include "conformal_pose/camera/camera_contract.hpp"
#include "conformal_pose/camera/pinhole.hpp"
#include "conformal_pose/core/scalar.hpp"
#include "conformal_pose/objective/losses.hpp"

namespace conformal_pose {

/// One correspondence: object point z (metres), weight W = Sigma^-1 (1/px^2, SPD), camera, loss.
/// Cost rho(r^T W r) with r = camera(R z + t) - x. An aggregate: fill the members directly.
/// @tparam Camera any model meeting camera/camera_contract.hpp (checked when instantiated).
/// @tparam Loss any loss meeting the contract of objective/losses.hpp.
template <class Camera = PinholeCamera<double>, class Loss = HuberLoss>
struct ReprojectionTerm {
  Eigen::Vector3d z = Eigen::Vector3d::Zero();  ///< object point in the object frame (m)
  Eigen::Matrix2d W = Eigen::Matrix2d::Identity();  ///< weight Sigma^-1 (1/px^2, SPD); identity = 1 px isotropic std
  Camera camera{};  ///< projection model (default-constructed: identity K for PinholeCamera)
  Loss loss{};  ///< robust loss on s = r^T W r (default parameters unless set)

  /// Cost of this correspondence; no depth check (a point behind the camera projects mirrored).
  /// @tparam T double or a (nested) Eigen::AutoDiffScalar.
  /// @param R object-to-camera rotation, orthogonal to second order (see the file description).
  /// @param t object-to-camera translation (m).
  /// @param x observed keypoint (px).
  /// @return rho(r^T W r) (whitened, unitless).
  template <class T>
  T operator()(const Eigen::Matrix<T, 3, 3>& R, const Eigen::Matrix<T, 3, 1>& t, const Eigen::Matrix<T, 2, 1>& x) const {
    CONFORMAL_POSE_CHECK_CAMERA(Camera, T);
    // Constants enter through times_constant (core/scalar.hpp): plain scaling, not the full
    // product rule of x * T(c), which is what makes this term cheap under nested autodiff.
    Eigen::Matrix<T, 3, 1> p;
    for (int i = 0; i < 3; ++i)
      p(i) = times_constant(R(i, 0), z(0)) + times_constant(R(i, 1), z(1)) + times_constant(R(i, 2), z(2)) + t(i);
    const Eigen::Matrix<T, 2, 1> r = camera(p) - x;
    // r^T W r = r0 (W00 r0 + (W01 + W10) r1) + W11 r1^2: two full products instead of three.
    const T s = r(0) * (times_constant(r(0), W(0, 0)) + times_constant(r(1), W(0, 1) + W(1, 0))) +
                times_constant(r(1) * r(1), W(1, 1));
    return loss(s);
  }
};

/// Detector for the objective-term contract: true iff `const Term&` is callable with (R 3x3,
/// t 3x1, x 2x1) of scalar T and returns something convertible to T.
template <class Term, class T, class = void>
struct is_objective_term : std::false_type {};
/// Specialisation picked when the call is well-formed: checks the return type.
template <class Term, class T>
struct is_objective_term<Term, T,
                         std::void_t<decltype(std::declval<const Term&>()(std::declval<const Eigen::Matrix<T, 3, 3>&>(),
                                                                            std::declval<const Eigen::Matrix<T, 3, 1>&>(),
                                                                            std::declval<const Eigen::Matrix<T, 2, 1>&>()))>>
    : std::is_convertible<decltype(std::declval<const Term&>()(std::declval<const Eigen::Matrix<T, 3, 3>&>(),
                                                               std::declval<const Eigen::Matrix<T, 3, 1>&>(),
                                                               std::declval<const Eigen::Matrix<T, 2, 1>&>())),
                          T> {};

/// The built-in term on the pinhole camera: the closed-form kernel of objective/pinhole_objective.hpp
/// computes exactly its derivatives.
template <class Loss>
using PinholeReprojectionTerm = ReprojectionTerm<PinholeCamera<double>, Loss>;

/// Whether a term has a member `W` (2x2) that takes the prediction's weight Sigma^-1.
template <class Term, class = void>
struct has_weight_member : std::false_type {};
/// Specialisation picked when `term.W = Eigen::Matrix2d()` is well-formed.
template <class Term>
struct has_weight_member<Term, std::void_t<decltype(std::declval<Term&>().W = Eigen::Matrix2d())>> : std::true_type {};

}  // namespace conformal_pose

/// Compile-time check that `Term` meets the objective-term contract for scalar `T`
/// (is_objective_term); expands to a static_assert whose message shows the required operator.
#define CONFORMAL_POSE_CHECK_OBJECTIVE_TERM(Term, T)                                                   \
  static_assert(::conformal_pose::is_objective_term<Term, T>::value,                                   \
                "objective term is missing `template <class T> T operator()(const Eigen::Matrix<T,3,3>& R, " \
                "const Eigen::Matrix<T,3,1>& t, const Eigen::Matrix<T,2,1>& x) const` (see objective/reprojection_term.hpp)")
