// Shared helpers for the tests: name-derived seeds, random scenes, matrix comparison.
#pragma once

#include <algorithm>
#include <cstdint>
#include <random>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <catch2/catch.hpp>

#include "conformal_pose/camera/pinhole.hpp"
#include "conformal_pose/core/kernel_isa.hpp"
#include "conformal_pose/core/pose.hpp"
#include "conformal_pose/objective/linearization.hpp"
#include "conformal_pose/rotation/so3.hpp"
#include "conformal_pose/scores/nonconformity_scores.hpp"

namespace cp_test {

/// For a test that compares the AVX2 kernel with the baseline one (core/kernel_isa.hpp): declares
/// `name`, which restores the default kernel cap when the test ends (or fails), caps the kernel at
/// Avx2 (the exact copies, in a fast-math build too), and returns from the test, with a warning,
/// when this build or CPU has no AVX2 kernel.
struct KernelIsaRestore {
  ~KernelIsaRestore() { conformal_pose::limit_kernel_isa(conformal_pose::KernelIsa::Avx2Fma); }
};
#define CP_TEST_NEED_AVX2_KERNEL(name)                                                                            \
  const cp_test::KernelIsaRestore name{};                                                                         \
  conformal_pose::limit_kernel_isa(conformal_pose::KernelIsa::Avx2);                                              \
  if (conformal_pose::kernel_isa() != conformal_pose::KernelIsa::Avx2) {                                          \
    WARN("no AVX2 kernel to compare in this build or on this CPU (kernel: "                                      \
         << conformal_pose::to_string(conformal_pose::kernel_isa()) << ")");                                      \
    return;                                                                                                       \
  }                                                                                                               \
  static_assert(true, "")

/// FNV-1a of the running test case's name: deterministic, different per test, no clock.
inline std::uint64_t seed_from_test_name(const std::string& salt = "") {
  const std::string name = Catch::getResultCapture().getCurrentTestName() + salt;
  std::uint64_t h = 1469598103934665603ull;
  for (unsigned char c : name) {
    h ^= c;
    h *= 1099511628211ull;
  }
  return h;
}

/// Occurrences of `what` in `s` (overlapping ones too), e.g. the elements of an SVG.
inline std::size_t count_occurrences(const std::string& s, const std::string& what) {
  std::size_t n = 0;
  for (std::size_t at = s.find(what); at != std::string::npos; at = s.find(what, at + 1)) ++n;
  return n;
}

inline std::mt19937_64 rng_for_test(const std::string& salt = "") { return std::mt19937_64(seed_from_test_name(salt)); }

/// |a - b| <= tol * max(1, |a|, |b|) in max-norm: relative, safe at near-zero norms.
template <class A, class B>
bool near(const Eigen::MatrixBase<A>& a, const Eigen::MatrixBase<B>& b, double tol) {
  const double scale = std::max({1.0, a.cwiseAbs().maxCoeff(), b.cwiseAbs().maxCoeff()});
  return (a - b).cwiseAbs().maxCoeff() <= tol * scale;
}
template <class A, class B>
double max_abs_diff(const Eigen::MatrixBase<A>& a, const Eigen::MatrixBase<B>& b) {
  return (a - b).cwiseAbs().maxCoeff();
}

inline Eigen::Matrix3d random_rotation(std::mt19937_64& rng) {
  std::normal_distribution<double> n(0.0, 1.0);
  Eigen::Vector4d q(n(rng), n(rng), n(rng), n(rng));
  q.normalize();
  return Eigen::Quaterniond(q(0), q(1), q(2), q(3)).toRotationMatrix();
}

/// The LINEMOD camera (Hinterstoisser et al. 2012; the K in the BOP LM-O camera.json).
inline conformal_pose::PinholeCamera<double> linemod_camera() {
  return conformal_pose::PinholeCamera<double>(572.4114, 573.57043, 325.2611, 242.04899);
}

struct Scene {
  conformal_pose::Pose<double> pose;
  std::vector<Eigen::Vector3d> points_obj;
  std::vector<Eigen::Vector2d> keypoints;  // exact projections
};

/// N object points in a cube of half-size `half` (m), object at `depth` m, random rotation,
/// all points in front of the camera.
inline Scene random_scene(std::mt19937_64& rng, int N, const conformal_pose::PinholeCamera<double>& cam,
                          double half = 0.1, double depth = 1.0) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Scene s;
  s.pose.R = random_rotation(rng);
  s.pose.t = Eigen::Vector3d(0.1 * u(rng), 0.1 * u(rng), depth);
  for (int n = 0; n < N; ++n) {
    Eigen::Vector3d p(half * u(rng), half * u(rng), half * u(rng));
    s.points_obj.push_back(p);
    s.keypoints.push_back(cam(Eigen::Vector3d(s.pose.transform(p))));
  }
  return s;
}

/// max over rows of |A_row - B_row|_inf / |B_row|_inf.
template <class A, class B>
double row_relative_error_of(const Eigen::MatrixBase<A>& a, const Eigen::MatrixBase<B>& b) {
  double worst = 0.0;
  for (Eigen::Index i = 0; i < a.rows(); ++i)
    worst = std::max(worst, (a.row(i) - b.row(i)).cwiseAbs().maxCoeff() / b.row(i).cwiseAbs().maxCoeff());
  return worst;
}

/// max |a - b| / max |b| (max-norms): how far a is from b, relative to b's largest entry.
template <class A, class B>
double relative_max_diff(const Eigen::MatrixBase<A>& a, const Eigen::MatrixBase<B>& b) {
  return max_abs_diff(a, b) / std::max(b.cwiseAbs().maxCoeff(), 1e-300);
}

/// One linearization of `objective` at `pose` with H_yx asked for, under the kernel cap `isa`, which
/// must be the kernel that then runs. precision: 0 double, 1 allow_single_precision, 2
/// allow_single_precision_hessian.
template <class Objective>
conformal_pose::Linearization linearize_under(conformal_pose::KernelIsa isa, const Objective& objective,
                                              const conformal_pose::Pose<double>& pose,
                                              conformal_pose::HessianKind kind, int precision) {
  conformal_pose::limit_kernel_isa(isa);
  REQUIRE(conformal_pose::kernel_isa() == isa);
  conformal_pose::Linearization lin;
  lin.with_H_yx = true;
  lin.allow_single_precision = precision == 1;
  lin.allow_single_precision_hessian = precision == 2;
  REQUIRE(objective.linearize(pose, kind, lin));
  return lin;
}

/// How far two region-pipeline results are apart, relative: pose (rotation entries, translation
/// over |t|), J (worst row), region (both ellipsoid shapes, over their largest entry).
struct ResultDifference {
  double pose = 0.0, J = 0.0, region = 0.0;
  void keep_worst(const ResultDifference& d) {
    pose = std::max(pose, d.pose);
    J = std::max(J, d.J);
    region = std::max(region, d.region);
  }
};
template <class Result>
ResultDifference result_difference(const Result& a, const Result& b) {
  ResultDifference d;
  d.pose = std::max(max_abs_diff(a.pose().R, b.pose().R), max_abs_diff(a.pose().t, b.pose().t) / b.pose().t.norm());
  d.J = row_relative_error_of(a.J_pose_keypoints(), b.J_pose_keypoints());
  d.region = std::max(relative_max_diff(a.region.rotation.shape, b.region.rotation.shape),
                      relative_max_diff(a.region.translation.shape, b.region.translation.shape));
  return d;
}

/// bench_region's scene of N keypoints on the LINEMOD camera: a 20 cm object 1 m away, 3 px by 2 px
/// anisotropic noise, Mahalanobis regions at q = 3; with `outliers`, every fifth keypoint 40 px off.
struct DenseScene {
  conformal_pose::PinholeCamera<double> camera = linemod_camera();
  std::vector<Eigen::Vector3d> points;
  conformal_pose::KeypointPrediction<double> predictions;
  conformal_pose::KeypointRegions<double> regions;
};
inline DenseScene dense_scene(int N, bool outliers) {
  std::mt19937_64 rng(1000 + N + (outliers ? 7 : 0));
  std::uniform_real_distribution<double> u(-0.1, 0.1);
  std::normal_distribution<double> g(0.0, 1.0);
  const conformal_pose::Pose<double> truth{conformal_pose::so3_exp(Eigen::Vector3d(0.4, -0.3, 0.2)),
                                           Eigen::Vector3d(0.05, -0.03, 1.0)};
  const Eigen::Matrix2d cov = (Eigen::Matrix2d() << 9.0, 1.0, 1.0, 4.0).finished();
  DenseScene d;
  for (int n = 0; n < N; ++n) {
    d.points.emplace_back(u(rng), u(rng), u(rng));
    Eigen::Vector2d x = d.camera(Eigen::Vector3d(truth.transform(d.points.back())));
    x += Eigen::Vector2d(3 * g(rng), 2 * g(rng));
    if (outliers && n % 5 == 0) x += Eigen::Vector2d(40.0, -40.0);
    d.predictions.emplace_back(x, cov);
  }
  for (const auto& p : d.predictions)
    d.regions.push_back(conformal_pose::score_region<conformal_pose::MahalanobisScore>(p, 3.0));
  return d;
}

}  // namespace cp_test
