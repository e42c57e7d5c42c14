// The opt-in fast-math kernel (CONFORMAL_POSE_FAST_MATH, core/kernel_isa.hpp): chosen where the CPU
// has AVX2 and FMA, capped by limit_kernel_isa, and within rounding of the exact AVX2 copy, which
// the same process runs under the cap Avx2. Built header-only with the define (tests/CMakeLists.txt).
#include <algorithm>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <catch2/catch.hpp>

#include "conformal_pose/objective/pinhole_objective.hpp"
#include "conformal_pose/pipeline/deterministic_region.hpp"
#include "conformal_pose/rotation/euler_zyx.hpp"
#include "test_util.hpp"

namespace cp = conformal_pose;

namespace {

// Returns false, with a warning, where this build or CPU has no fast-math kernel. Where both have
// it (probed here, not through the library), the library must choose it under the default cap.
bool fast_math_kernel_runs() {
#if CONFORMAL_POSE_DISPATCH_AVX2_FMA
  __builtin_cpu_init();
  if (__builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma")) {
    REQUIRE(cp::kernel_isa() == cp::KernelIsa::Avx2Fma);
    return true;
  }
#endif
  WARN("no fast-math kernel in this build or on this CPU (kernel: " << cp::to_string(cp::kernel_isa()) << ")");
  return false;
}

}  // namespace

TEST_CASE("fast math: the AVX2 and FMA kernel is the default where it runs, and the cap holds it back", "[isa]") {
  CHECK(std::string(cp::to_string(cp::KernelIsa::Avx2Fma)) == "avx2+fma");
  if (!fast_math_kernel_runs()) return;
  const cp_test::KernelIsaRestore restore;
  CHECK(cp::limit_kernel_isa(cp::KernelIsa::Avx2) == cp::KernelIsa::Avx2Fma);
  CHECK(cp::kernel_isa() == cp::KernelIsa::Avx2);
  CHECK(cp::limit_kernel_isa(cp::KernelIsa::Baseline) == cp::KernelIsa::Avx2);
  CHECK(cp::kernel_isa() == cp::KernelIsa::Baseline);
  // A cap that is no KernelIsa is refused, and the cap stays as it was.
  CHECK_THROWS_WITH(cp::limit_kernel_isa(static_cast<cp::KernelIsa>(-1)),
                    "kernel ISA cap must be KernelIsa::Baseline, KernelIsa::Avx2 or KernelIsa::Avx2Fma (got -1)");
  CHECK(cp::kernel_isa() == cp::KernelIsa::Baseline);
  cp::limit_kernel_isa(cp::KernelIsa::Avx2Fma);
  CHECK(cp::kernel_isa() == cp::KernelIsa::Avx2Fma);
}

TEMPLATE_TEST_CASE("fast math: linearizations within rounding of the exact kernel, and not its bits", "[isa][linearization]",
                   cp::HuberLoss, cp::CauchyLoss) {
  if (!fast_math_kernel_runs()) return;
  const cp_test::KernelIsaRestore restore;
  int double_passes = 0, double_passes_with_other_bits = 0;
  double worst_double = 0.0, worst_single = 0.0;
  for (int N : {9, 13, 67, 1024}) {  // remainders 1, 1, 3, 0
    const cp_test::DenseScene d = cp_test::dense_scene(N, true);
    cp::PinholeObjective<TestType> objective(d.camera, d.points, TestType());
    for (int n = 0; n < N; ++n)
      objective.observe(static_cast<std::size_t>(n), d.predictions[static_cast<std::size_t>(n)].mean(),
                        d.predictions[static_cast<std::size_t>(n)].cov().inverse());
    cp::Pose<double> off{cp::so3_exp(Eigen::Vector3d(0.41, -0.28, 0.19)), Eigen::Vector3d(0.052, -0.031, 1.004)};
    for (cp::HessianKind kind : {cp::HessianKind::Exact, cp::HessianKind::GaussNewton, cp::HessianKind::RobustGaussNewton}) {
      for (int precision = 0; precision < 3; ++precision) {
        CAPTURE(N, cp::to_string(kind), precision);
        const cp::Linearization exact = cp_test::linearize_under(cp::KernelIsa::Avx2, objective, off, kind, precision);
        const cp::Linearization fast = cp_test::linearize_under(cp::KernelIsa::Avx2Fma, objective, off, kind, precision);
        CHECK(fast.single_precision == exact.single_precision);
        CHECK(fast.single_precision_hessian == exact.single_precision_hessian);
        CHECK(fast.with_H_yx == exact.with_H_yx);
        const double scale = exact.gradient_scale;
        const double dg = cp_test::max_abs_diff(fast.gradient, exact.gradient) / scale;
        const double dH = cp_test::relative_max_diff(fast.H_yy, exact.H_yy);
        const double dc = std::abs(fast.cost - exact.cost) / exact.cost;
        const double ds = std::abs(fast.gradient_scale - scale) / scale;
        if (exact.single_precision || exact.single_precision_hessian) {
          // The float sums round differently once products are fused: float rounding, as the
          // exact kernel's own single-precision passes against double (test_ift).
          CHECK(dg <= 1e-7);
          CHECK(dH <= 1e-6);
          CHECK(ds <= 3e-7);
          CHECK(dc <= 1e-13);  // the cost is double on every path
          worst_single = std::max({worst_single, dg, dH, ds});
          continue;
        }
        const double dx = exact.with_H_yx ? cp_test::relative_max_diff(fast.H_yx, exact.H_yx) : 0.0;
        CHECK(std::max({dg, dH, dc, ds, dx}) <= 1e-12);
        worst_double = std::max({worst_double, dg, dH, dc, ds, dx});
        ++double_passes;
        double_passes_with_other_bits += fast.gradient != exact.gradient || fast.H_yy != exact.H_yy ||
                                         fast.cost != exact.cost || fast.H_yx != exact.H_yx;
      }
    }
  }
  // Fused products round once instead of twice: were no double pass to change in a bit, the copy
  // would not be using FMA at all.
  CHECK(double_passes_with_other_bits > double_passes / 2);
  WARN("fast math against the exact kernel, worst relative difference: double passes " << worst_double
       << ", single-precision passes " << worst_single << "; " << double_passes_with_other_bits << " of "
       << double_passes << " double passes differ in some bit");
}

TEST_CASE("fast math: poses, Jacobians and regions within 1e-9 of the exact kernel on dense scenes", "[isa][estimator]") {
  // bench_region's scenes, and with a fifth of the keypoints 40 px off. The issue asked 1e-7
  // relative of the fast-math kernel (issue 33); it keeps the exact copies' own bound, 1e-9
  // (test_pose_estimator). Seen: pose 2e-14, J 8e-13, region 2e-13.
  if (!fast_math_kernel_runs()) return;
  const cp_test::KernelIsaRestore restore;
  using Pipeline = cp::DeterministicPoseRegion<cp::EulerZYX, cp::HuberLoss>;
  cp_test::ResultDifference worst;
  for (int N : {9, 16, 64, 256, 1024, 4096}) {
    for (bool outliers : {false, true}) {
      CAPTURE(N, outliers);
      const cp_test::DenseScene d = cp_test::dense_scene(N, outliers);
      Pipeline est[2] = {Pipeline(d.camera, d.points), Pipeline(d.camera, d.points)};
      const Pipeline::Result* r[2];
      for (int fma = 0; fma < 2; ++fma) {
        cp::limit_kernel_isa(fma ? cp::KernelIsa::Avx2Fma : cp::KernelIsa::Avx2);
        r[fma] = &est[fma].estimate(d.predictions, d.regions);
        REQUIRE(r[fma]->ok());
      }
      const cp_test::ResultDifference diff = cp_test::result_difference(*r[1], *r[0]);
      CHECK(diff.pose <= 1e-9);
      CHECK(diff.J <= 1e-9);
      CHECK(diff.region <= 1e-9);
      worst.keep_worst(diff);
    }
  }
  WARN("fast math against the exact kernel, worst relative difference: pose " << worst.pose << ", J " << worst.J
                                                                              << ", region " << worst.region);
}
