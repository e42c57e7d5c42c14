/// @file
/// Errors, assertions and numerical tolerances shared by every header.
///
/// Misuse of the API is reported as conformal_pose::invalid_argument (a std::invalid_argument);
/// a violated internal invariant (CONFORMAL_POSE_ASSERT, debug builds only) as std::logic_error.
/// Numerical failures (degenerate geometry, no convergence, a singular chart) are not exceptions
/// but status values (PnpStatus, IftStatus, PoseRegionStatus, PipelineStatus).
///
/// Why some functions of doubles are written `template <class U = void>`, and some classes of fixed
/// types as a template on the scalar with a double alias (BasicEllipsoid3 / Ellipsoid3,
/// BasicEpnpInitializer / EpnpInitializer): a non-template inline body is compiled, with every
/// Eigen solver it calls, in each file that includes its header; a template's body only in a file
/// that uses it. A call reads the same either way. A template body is still checked where it is
/// written, though, and so are the Eigen expression types of its fixed-type code: such a body
/// spells its types `detail::Deferred<U, Matrix6d>` (below), which defers them to the call too.
///
/// The compiled mode (CMake target conformal_pose::compiled, option CONFORMAL_POSE_BUILD_COMPILED)
/// compiles the default instantiations once (src/). A file that links it gets CONFORMAL_POSE_COMPILED
/// defined, and the headers then declare those instantiations `extern template`: such a file compiles
/// declarations where it would have compiled EPnP, the LM, the IFT and the regions. Only bodies
/// defined outside their class (and function templates not declared inline) can be declared so:
/// the compiler instantiates an inline body for inlining whatever the declaration says.
///
/// Read next: `core/pose.hpp` (the pose convention every header uses) and `core/types.hpp` (the
/// 6-D pose chart's Eigen types).
#pragma once

#include <cmath>
#include <cstdio>
#include <limits>
#include <stdexcept>
#include <string>
#include <tuple>
#include <type_traits>

#include <Eigen/Core>

/// 1 when the headers declare the compiled mode's instances extern: CONFORMAL_POSE_COMPILED is
/// defined, and not to 0 (conformal_pose::compiled sets it to 1; `-DCONFORMAL_POSE_COMPILED`, an
/// empty definition, counts as on). The second test tells an empty definition from 0: `0 - - 1`.
#if defined(CONFORMAL_POSE_COMPILED) && !((CONFORMAL_POSE_COMPILED + 0) == 0 && (0 - CONFORMAL_POSE_COMPILED - 1) == -1)
#define CONFORMAL_POSE_EXTERN_INSTANCES 1
#else
#define CONFORMAL_POSE_EXTERN_INSTANCES 0
#endif

/// `, T`: the step that spells a list X-macro's types as template arguments (see BuiltinLosses).
#define CONFORMAL_POSE_COMMA_THEN(T) , T
/// `X(T)`: how a one-argument list X-macro is made from its two-argument form (see BuiltinLosses).
#define CONFORMAL_POSE_APPLY(X, T) X(T)

namespace conformal_pose {

namespace detail {
/// std::tuple of every type but the first: `void` and then a list X-macro expanded with
/// CONFORMAL_POSE_COMMA_THEN (a leading comma cannot start a template argument list).
template <class First, class... Rest>
struct tuple_of_rest {
  using type = std::tuple<Rest...>;  ///< std::tuple<Rest...>
};

/// T, as a type that depends on U (see the file comment): in a `template <class U = void>` body, code
/// on `Deferred<U, T>` values is dependent, so its Eigen expression types are built only in a file
/// that calls the function, not in every file that includes its header.
template <class U, class T>
struct DeferredType {
  using type = T;  ///< T
};
/// T, spelled to depend on U (DeferredType).
template <class U, class T>
using Deferred = typename DeferredType<U, T>::type;
}  // namespace detail

/// Misuse of the API (a value outside its domain, sizes that do not match, NaN input).
/// The message names the offending argument and, where there is one, its value.
class invalid_argument : public std::invalid_argument {
 public:
  using std::invalid_argument::invalid_argument;
};

namespace detail {

[[noreturn]] inline void assert_failed(const char* expr, const char* file, int line) {
  throw std::logic_error(std::string("conformal_pose internal invariant violated: ") + expr + " (" + file + ':' +
                         std::to_string(line) + ')');
}

/// A number as the messages print it: integers in decimal, floating point with 17 significant
/// digits (what an ostream with precision 17 prints; <cstdio> keeps <sstream> out of every header).
template <class T>
std::string to_string(const T& v) {
  static_assert(std::is_arithmetic_v<T>, "detail::to_string formats numbers");
  if constexpr (std::is_floating_point_v<T>) {
    char buffer[32];
    std::snprintf(buffer, sizeof buffer, "%.17g", static_cast<double>(v));
    return buffer;
  } else if constexpr (std::is_same_v<T, bool>) {
    return v ? "1" : "0";
  } else {
    return std::to_string(v);
  }
}

/// Throws conformal_pose::invalid_argument with "what: value".
template <class T>
[[noreturn]] void throw_invalid(const std::string& what, const T& value) {
  throw invalid_argument(what + " (got " + to_string(value) + ")");
}
[[noreturn]] inline void throw_invalid(const std::string& what) { throw invalid_argument(what); }

}  // namespace detail

/// True when every entry of m is finite (no NaN, no inf). Public: applications validate their own
/// data with it, the library its inputs.
/// @tparam Derived any Eigen dense expression; entries are compared as double.
/// @param m matrix or vector of any shape (0 entries: true).
/// @return false as soon as one entry is NaN or +-inf, true otherwise.
template <class Derived>
bool all_finite(const Eigen::MatrixBase<Derived>& m) {
  for (Eigen::Index j = 0; j < m.cols(); ++j)
    for (Eigen::Index i = 0; i < m.rows(); ++i)
      if (!std::isfinite(static_cast<double>(m(i, j)))) return false;
  return true;
}

namespace detail {
using ::conformal_pose::all_finite;
}  // namespace detail

/// On the hot kernels that evaluate a user's term in nested autodiff (objective/term_objective.hpp)
/// and on the pinhole linearization loops (objective/pinhole_objective.hpp): inline every call
/// inside the function, Eigen's expression kernels included. Without it GCC's inlining of
/// those kernels depends on what else the translation unit instantiates, and the same code ran
/// 2-3x slower in a larger file (bench_ift). Only in optimised builds without AddressSanitizer:
/// under GCC's ASan + UBSan at -O1 -g the flattened function took over half an hour to compile
/// (examples/custom_objective.cpp; 3 min without). Define CONFORMAL_POSE_NO_FLATTEN to opt out
/// (for a term that calls something large).
#if defined(__SANITIZE_ADDRESS__)
#define CONFORMAL_POSE_DETAIL_ASAN 1
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
#define CONFORMAL_POSE_DETAIL_ASAN 1
#endif
#endif
#if !defined(CONFORMAL_POSE_NO_FLATTEN) && !defined(CONFORMAL_POSE_DETAIL_ASAN) && defined(__OPTIMIZE__) && \
    (defined(__GNUC__) || defined(__clang__))
#define CONFORMAL_POSE_FLATTEN __attribute__((flatten))
#else
#define CONFORMAL_POSE_FLATTEN
#endif

/// On the per-term kernel of the built-in objective (objective/pinhole_objective.hpp): inlined into
/// each loader, so the packet and the scalar paths each become one straight-line body. Left to
/// itself GCC 12 keeps the packet kernel out of line, and then fails on it with an internal
/// compiler error at -O3 -g (regcprop.cc, find_oldest_value_reg).
#if defined(__GNUC__) || defined(__clang__)
#define CONFORMAL_POSE_ALWAYS_INLINE __attribute__((always_inline)) inline
#elif defined(_MSC_VER)
#define CONFORMAL_POSE_ALWAYS_INLINE __forceinline
#else
#define CONFORMAL_POSE_ALWAYS_INLINE inline
#endif

/// Before a loop with a small trip count fixed at compile time (the 4x4 to 6x6 kernels of
/// core/spd_solve.hpp, pnp/epnp.hpp, ift/ift.hpp): unrolled fully, their matrices stay in
/// registers (GCC at -O3 keeps the triangular loops of a 6x6 LDL^T rolled, with L on the stack; same
/// operations, same bits either way). Off under AddressSanitizer, as CONFORMAL_POSE_FLATTEN: clang
/// with -fsanitize=fuzzer,address,undefined at -O1 spends many minutes on the unrolled code. Define
/// CONFORMAL_POSE_NO_UNROLL to opt out.
#if defined(CONFORMAL_POSE_NO_UNROLL) || defined(CONFORMAL_POSE_DETAIL_ASAN)
#define CONFORMAL_POSE_UNROLL
#elif defined(__clang__)
#define CONFORMAL_POSE_UNROLL _Pragma("unroll")
#elif defined(__GNUC__) && __GNUC__ >= 8
#define CONFORMAL_POSE_UNROLL _Pragma("GCC unroll 16")
#else
#define CONFORMAL_POSE_UNROLL
#endif

/// Internal invariants; compiled out under NDEBUG. Never used to check user input.
#ifdef NDEBUG
#define CONFORMAL_POSE_ASSERT(expr) ((void)0)
#else
#define CONFORMAL_POSE_ASSERT(expr) \
  ((expr) ? (void)0 : ::conformal_pose::detail::assert_failed(#expr, __FILE__, __LINE__))
#endif

/// Tolerances. Specialize for a custom scalar (an autodiff type inherits the double values
/// through its value type, see ift/).
template <class Scalar>
struct Constants {
  /// Below this an angle is treated as zero and series expansions are used.
  /// @return 1e-8 rad.
  static Scalar small_angle() { return Scalar(1e-8); }
  /// Relative tolerance for symmetry / positive-definiteness checks of user matrices.
  /// @return 1e-9 (relative to the matrix's scale).
  static Scalar spd_tolerance() { return Scalar(1e-9); }
  /// The circle constant, for degree / radian conversions and angle wrapping.
  /// @return pi to the precision of Scalar.
  static Scalar pi() { return Scalar(3.14159265358979323846264338327950288); }
  /// Radians -> degrees factor (regions and chart errors are in degrees).
  /// @return 180 / pi, degrees per radian (multiply an angle in rad to get deg).
  static Scalar deg_per_rad() { return Scalar(180) / pi(); }
  /// Degrees -> radians factor.
  /// @return pi / 180, radians per degree (multiply an angle in deg to get rad).
  static Scalar rad_per_deg() { return pi() / Scalar(180); }
};

/// Tolerances for code instantiated with Scalar = float: looser than the double ones, since float
/// resolves only ~1.2e-7 relative.
template <>
struct Constants<float> {
  /// Below this an angle is treated as zero and series expansions are used.
  /// @return 1e-4 rad.
  static float small_angle() { return 1e-4f; }
  /// Relative tolerance for symmetry / positive-definiteness checks in float.
  /// @return 1e-5.
  static float spd_tolerance() { return 1e-5f; }
  /// The circle constant in float.
  /// @return pi rounded to float.
  static float pi() { return 3.14159265358979f; }
  /// Radians -> degrees factor.
  /// @return 180 / pi, degrees per radian.
  static float deg_per_rad() { return 180.0f / pi(); }
  /// Degrees -> radians factor.
  /// @return pi / 180, radians per degree.
  static float rad_per_deg() { return pi() / 180.0f; }
};

}  // namespace conformal_pose
