/// @file
/// Not public API. The four-double and eight-float lanes the AVX2 copy of the pinhole kernel
/// computes in (core/kernel_isa.hpp says why it cannot use Eigen's packets): GCC vector types with
/// Eigen::Array's operators, and the conversions between them and Eigen arrays.
#pragma once

#include <cstring>

#include <Eigen/Core>

#include "conformal_pose/core/kernel_isa.hpp"

namespace conformal_pose {
namespace detail {

#if CONFORMAL_POSE_DISPATCH_AVX2
/// L lanes of T in one GCC vector (32 bytes: one AVX register), with the operators the pinhole
/// kernel's lane code uses (the same as Eigen::Array's): lane-wise + - * / and negation, scalars
/// broadcast, lane l by operator(). Meant to be inlined into a target("avx2") function only: out of
/// line, in code compiled for SSE2, GCC would split every operation in two.
template <class T, int L>
struct NativeLanes {
  using Scalar = T;
  typedef T Vec __attribute__((vector_size(sizeof(T) * L)));
  Vec v;

  NativeLanes() = default;
  NativeLanes(T x) : v(Vec{} + x) {}  // NOLINT: broadcast, as Eigen::Array's scalar constructor
  static NativeLanes from(const Vec& x) {
    NativeLanes r;
    r.v = x;
    return r;
  }
  static NativeLanes load(const T* p) {
    NativeLanes r;
    std::memcpy(&r.v, p, sizeof(Vec));
    return r;
  }
  T operator()(int l) const { return v[l]; }

  friend NativeLanes operator+(const NativeLanes& a, const NativeLanes& b) { return from(a.v + b.v); }
  friend NativeLanes operator-(const NativeLanes& a, const NativeLanes& b) { return from(a.v - b.v); }
  friend NativeLanes operator*(const NativeLanes& a, const NativeLanes& b) { return from(a.v * b.v); }
  friend NativeLanes operator/(const NativeLanes& a, const NativeLanes& b) { return from(a.v / b.v); }
  friend NativeLanes operator-(const NativeLanes& a) { return from(-a.v); }
  NativeLanes& operator+=(const NativeLanes& b) {
    v += b.v;
    return *this;
  }
  NativeLanes& operator-=(const NativeLanes& b) {
    v -= b.v;
    return *this;
  }
};
using Lanes4d = NativeLanes<double, 4>;
using Lanes8f = NativeLanes<float, 8>;

template <class T, int L>
inline NativeLanes<T, L> lane_abs(const NativeLanes<T, L>& x) {
  // Clear the sign bit, as std::abs (-0 -> +0, NaN stays NaN).
  using Bits = std::conditional_t<sizeof(T) == 8, long long, int>;
  typedef Bits IVec __attribute__((vector_size(sizeof(T) * L)));
  const IVec mask = IVec{} + static_cast<Bits>(~(Bits(1) << (8 * sizeof(T) - 1)));
  using Vec = typename NativeLanes<T, L>::Vec;
  return NativeLanes<T, L>::from((Vec)((IVec)x.v & mask));  // vector casts keep the bits
}
/// c < 0 ? a : b, per lane.
template <class T, int L>
inline NativeLanes<T, L> lane_if_negative(const NativeLanes<T, L>& c, const NativeLanes<T, L>& a,
                                          const NativeLanes<T, L>& b) {
  return NativeLanes<T, L>::from(c.v < T(0) ? a.v : b.v);
}
inline Lanes4d lane_inverse(const Lanes4d& x) { return Lanes4d::from(1.0 / x.v); }

/// Lanes to and from Eigen arrays (the loss's evaluate4, the final sums): a store and a load.
template <class T, int L>
inline Eigen::Array<T, L, 1> to_eigen(const NativeLanes<T, L>& x) {
  Eigen::Array<T, L, 1> r;
  std::memcpy(r.data(), &x.v, sizeof(x.v));
  return r;
}
template <class T, int L>
inline NativeLanes<T, L> from_eigen(const Eigen::Array<T, L, 1>& x) {
  return NativeLanes<T, L>::load(x.data());
}

/// Two blocks of four doubles as eight floats (lo in lanes 0-3, hi in 4-7), and an eight-float sum
/// back to four doubles, lanes l and l + 4 added in double: as the Eigen overloads of
/// objective/pinhole_objective.hpp.
inline Lanes8f to_single(const Lanes4d& lo, const Lanes4d& hi) {
  typedef float F4 __attribute__((vector_size(16)));
  const F4 a = __builtin_convertvector(lo.v, F4), b = __builtin_convertvector(hi.v, F4);
  return Lanes8f::from(Lanes8f::Vec{a[0], a[1], a[2], a[3], b[0], b[1], b[2], b[3]});
}
inline Lanes4d to_double_lanes(const Lanes8f& x) {
  typedef float F4 __attribute__((vector_size(16)));
  const F4 lo{x.v[0], x.v[1], x.v[2], x.v[3]}, hi{x.v[4], x.v[5], x.v[6], x.v[7]};
  return Lanes4d::from(__builtin_convertvector(lo, Lanes4d::Vec) + __builtin_convertvector(hi, Lanes4d::Vec));
}
#endif

}  // namespace detail
}  // namespace conformal_pose
