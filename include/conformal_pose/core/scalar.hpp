/// @file
/// Helpers for code templated on Scalar (double, float, Eigen::AutoDiffScalar, nested autodiff).
///
/// Why: in Eigen's AutoDiffScalar a plain constant c in `x * T(c)` becomes a full autodiff number
/// whose derivatives are zero, and the product rule is then paid in full. For the nested type of
/// the IFT (ift/ift.hpp: 6 outer x 8 inner derivatives) that is 7 products of 8-vectors with
/// their own product rule, about 360 flops, where scaling every stored number by c costs 63.
/// times_constant(x, c) is that scaling, for any depth of nesting; it equals x * c exactly.
///
/// Read next: `ift/ift.hpp` (the nested autodiff this is for) and `objective/losses.hpp` (a user of it).
#pragma once

#include <type_traits>

#include <Eigen/Core>
#include <unsupported/Eigen/AutoDiff>

namespace conformal_pose {
namespace detail {

/// The arithmetic type at the bottom of a type with a `Scalar` member, followed down: an autodiff
/// number (nested or not: its Scalar is that of its derivatives), an Eigen array (the kernel's lane
/// packets), or the type itself (double, float, bench_kernel's operation counter).
template <class T, class = void>
struct base_scalar {
  using type = T;
};
template <class T>
struct base_scalar<T, std::void_t<typename T::Scalar>> {
  using type = typename base_scalar<typename T::Scalar>::type;
};

}  // namespace detail

/// x * c for a plain constant c: double, float, or any scalar type constructible from double.
/// @tparam T the scalar type (the autodiff overload below is chosen for Eigen::AutoDiffScalar).
/// @param x the value to scale.
/// @param c the constant, converted to T.
/// @return x * T(c).
template <class T>
T times_constant(const T& x, double c) {
  return x * T(c);
}

/// x * c for an autodiff x (also an unevaluated autodiff expression): value and every derivative
/// scaled by c, recursively.
/// @tparam DerType the derivative type of the autodiff scalar (may be an expression or a nested
///   autodiff vector).
/// @param x the autodiff number to scale.
/// @param c the constant.
/// @return an evaluated AutoDiffScalar with value x.value() * c and derivatives x.derivatives() * c;
///   bit-identical to x * c.
template <class DerType>
Eigen::AutoDiffScalar<typename Eigen::internal::remove_all<DerType>::type::PlainObject> times_constant(
    const Eigen::AutoDiffScalar<DerType>& x, double c) {
  using Plain = typename Eigen::internal::remove_all<DerType>::type::PlainObject;
  using Base = typename detail::base_scalar<typename Plain::Scalar>::type;
  return Eigen::AutoDiffScalar<Plain>(times_constant(x.value(), c), Plain(x.derivatives() * static_cast<Base>(c)));
}

}  // namespace conformal_pose
