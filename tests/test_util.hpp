// Shared helpers for the tests: name-derived seeds, random scenes, matrix comparison.
#pragma once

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
#include "conformal_pose/rotation/so3.hpp"

namespace cp_test {

/// For a test that compares the AVX2 kernel with the baseline one (core/kernel_isa.hpp): returns from
/// the test, with a warning, when this build or CPU has no AVX2 kernel; otherwise declares `name`,
/// which lifts the kernel cap again when the test ends (or fails).
struct KernelIsaRestore {
  ~KernelIsaRestore() { conformal_pose::limit_kernel_isa(conformal_pose::KernelIsa::Avx2); }
};
#define CP_TEST_NEED_AVX2_KERNEL(name)                                                                            \
  if (conformal_pose::kernel_isa() != conformal_pose::KernelIsa::Avx2) {                                          \
    WARN("no AVX2 kernel to compare in this build or on this CPU (kernel: "                                      \
         << conformal_pose::to_string(conformal_pose::kernel_isa()) << ")");                                      \
    return;                                                                                                       \
  }                                                                                                               \
  const cp_test::KernelIsaRestore name {}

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

}  // namespace cp_test
