/// @file
/// Run-time choice of the per-keypoint kernel's instruction set: kernel_isa(), limit_kernel_isa().
///
/// Eigen picks its packets when a translation unit is compiled: a default x86-64 build (no -march)
/// gets SSE2, two doubles per instruction, whatever CPU runs it. The pinhole objective's blocked
/// kernel (objective/detail/pinhole_kernel.hpp) is the one loop whose cost grows with N, so it alone
/// is also compiled for AVX2 (GCC's target attribute) in such builds and chosen at run time when
/// the CPU has AVX2. The AVX2 copy computes in GCC vector types (objective/detail/lanes.hpp: Eigen
/// cannot switch its packets inside one translation unit) and without FMA, so every double lane does
/// the same IEEE operations in the same order as the SSE2 copy: a double linearization has the same
/// bits on either (test_ift). The single-precision passes the refiner makes far from the minimum
/// sum their floats eight lanes wide instead of four, so they agree to float rounding; the poses
/// and regions they lead to agree to the refiner's tolerance (test_pose_estimator).
///
/// Fast math (opt-in): define CONFORMAL_POSE_FAST_MATH in every translation unit (CMake option
/// CONFORMAL_POSE_FAST_MATH) and such a build also carries a copy compiled for AVX2 and FMA, which
/// the compiler may contract products and sums into (GCC does unless -ffp-contract=off). It is
/// chosen on CPUs with both and rounds differently: poses, Jacobians and regions agree with the
/// exact kernel's within 1e-9 relative (test_fast_math; 8e-13 seen), not to the bit, and differ
/// between CPUs with and without FMA. It is for users who want dense speed more than bits that
/// every x86-64 CPU reproduces; limit_kernel_isa(KernelIsa::Avx2) holds such a build to the exact
/// copies.
///
/// The AVX2 copy is built when the compiler is GCC on x86-64, optimising, without AddressSanitizer,
/// and the translation unit's own flags lack AVX2 (with -march=x86-64-v3 Eigen already uses AVX and
/// FMA, and there is nothing to choose). Define CONFORMAL_POSE_NO_DISPATCH to build the portable
/// kernel only. Clang and MSVC builds run the kernel of their flags. As with Eigen itself, compile
/// every translation unit of a program with the same instruction-set flags: inline functions built
/// with -mavx2 in one and without in another are two definitions of one function, and the linker
/// keeps either.
///
/// Read next: `objective/pinhole_objective.hpp` (the objective whose kernel these choose between) and
/// `core/common.hpp` (CONFORMAL_POSE_FLATTEN, CONFORMAL_POSE_ALWAYS_INLINE).
#pragma once

#include <array>
#include <atomic>

#include "conformal_pose/core/common.hpp"
#include "conformal_pose/core/names.hpp"

/// 1 when this translation unit carries the AVX2 copy of the per-keypoint kernel (GCC >= 9 on
/// x86-64, optimising, no AddressSanitizer, no -mavx2 already, CONFORMAL_POSE_NO_DISPATCH not
/// defined), 0 otherwise. Set by the library; do not define it yourself.
#if !defined(CONFORMAL_POSE_NO_DISPATCH) && defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && \
    defined(__OPTIMIZE__) && !defined(CONFORMAL_POSE_DETAIL_ASAN) && !defined(__AVX2__) && __GNUC__ >= 9
#define CONFORMAL_POSE_DISPATCH_AVX2 1
#else
#define CONFORMAL_POSE_DISPATCH_AVX2 0
#endif

/// 1 when this translation unit also carries the AVX2 and FMA copy: CONFORMAL_POSE_DISPATCH_AVX2 and
/// CONFORMAL_POSE_FAST_MATH defined. Set by the library; do not define it yourself.
#if CONFORMAL_POSE_DISPATCH_AVX2 && defined(CONFORMAL_POSE_FAST_MATH)
#define CONFORMAL_POSE_DISPATCH_AVX2_FMA 1
#else
#define CONFORMAL_POSE_DISPATCH_AVX2_FMA 0
#endif

namespace conformal_pose {

/// The instruction set of the per-keypoint kernel, in increasing order: Baseline, the build's own
/// (SSE2 in a default x86-64 build; AVX2 and FMA with -march=x86-64-v3); Avx2, the AVX2 copy a
/// default GCC build carries for CPUs that have it, with the baseline's bits; Avx2Fma, the AVX2
/// and FMA copy of a CONFORMAL_POSE_FAST_MATH build, to rounding.
enum class KernelIsa { Baseline, Avx2, Avx2Fma };

/// The front ends' names (core/names.hpp: from_string<KernelIsa>, enum_choices<KernelIsa>).
/// The unnamed KernelIsa parameter is a tag selecting this overload.
/// @return the three (kernel, name) pairs: "baseline", "avx2", "avx2+fma".
constexpr std::array<EnumName<KernelIsa>, 3> enum_names(KernelIsa) {
  return {{{KernelIsa::Baseline, "baseline"}, {KernelIsa::Avx2, "avx2"}, {KernelIsa::Avx2Fma, "avx2+fma"}}};
}
/// Name of an instruction-set choice, for logs, benchmarks and the front ends.
/// @param isa the kernel choice.
/// @return its name in enum_names(KernelIsa), "unknown" for a value that is no KernelIsa (static storage).
inline const char* to_string(KernelIsa isa) { return name_in(enum_names(isa), isa); }

namespace detail {
inline std::atomic<int>& kernel_isa_limit() {
  static std::atomic<int> limit{static_cast<int>(KernelIsa::Avx2Fma)};
  return limit;
}
inline bool cpu_has_avx2() {
#if CONFORMAL_POSE_DISPATCH_AVX2
  static const bool has = [] {
    __builtin_cpu_init();  // safe before main, where static initialisers may run
    return __builtin_cpu_supports("avx2") != 0;  // libgcc also checks that the OS saves YMM state
  }();
  return has;
#else
  return false;
#endif
}
inline bool cpu_has_fma() {
#if CONFORMAL_POSE_DISPATCH_AVX2_FMA
  static const bool has = [] {
    __builtin_cpu_init();
    return __builtin_cpu_supports("fma") != 0;
  }();
  return has;
#else
  return false;
#endif
}
}  // namespace detail

/// The kernel PinholeObjective::linearize runs now: the highest of Avx2Fma, Avx2 and Baseline that
/// this build carries, the CPU runs and limit_kernel_isa has not ruled out.
/// @return the kernel the next linearization will use (thread-safe; the CPU is probed once).
inline KernelIsa kernel_isa() {
  const int cap = detail::kernel_isa_limit().load(std::memory_order_relaxed);
  if (!detail::cpu_has_avx2() || cap < static_cast<int>(KernelIsa::Avx2)) return KernelIsa::Baseline;
  return detail::cpu_has_fma() && cap >= static_cast<int>(KernelIsa::Avx2Fma) ? KernelIsa::Avx2Fma : KernelIsa::Avx2;
}

/// Caps the kernel's instruction set for the whole process (all threads): Baseline runs the build's
/// own kernel on any CPU, for measuring one against the other in one run (bench_region,
/// bench_kernel), testing both on one machine, or reproducing an SSE2 machine's numbers to the bit;
/// Avx2 holds a fast-math build to the exact copies. Returns the previous cap.
/// @param cap the highest KernelIsa allowed; the default cap, Avx2Fma, allows whatever the build
///   carries and the CPU runs. Any other value throws invalid_argument and leaves the cap unchanged.
/// @return the cap in force before this call.
inline KernelIsa limit_kernel_isa(KernelIsa cap) {
  if (!is_enumerator(cap))
    detail::throw_invalid("kernel ISA cap must be KernelIsa::Baseline, KernelIsa::Avx2 or KernelIsa::Avx2Fma",
                          static_cast<int>(cap));
  return static_cast<KernelIsa>(detail::kernel_isa_limit().exchange(static_cast<int>(cap)));
}

}  // namespace conformal_pose
