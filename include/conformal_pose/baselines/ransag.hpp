/// @file
/// RANSAG, the sampling baseline of Yang & Pavone (CVPR 2023, PURSE code): random P3P samples inside
/// the keypoint regions, averaged; and the region of its samples as convex hulls (docs/design.md 2.9).
///
/// Per trial (their algorithm): pick 3 distinct keypoints uniformly; in each of their regions draw
/// a point, direction uniform on the circle, radius u r with u uniform in [0, 1] (their choice,
/// RadiusSampling::Uniform; it concentrates draws near the centre, density ~ 1/rho) or sqrt(u) r
/// (AreaUniform: uniform over the disc). An ellipse {x : (x - c)^T S^-1 (x - c) <= 1} is the image
/// of the unit disc under x = c + L d, S = L L^T (Cholesky), so the same d serves both shapes.
/// Solve P3P (Lambda Twist, pnp/p3p.hpp) and keep EVERY solution (up to 4) under which all N
/// keypoints have positive depth and reproject inside all N regions.
/// Average (theirs): t = mean of kept t, R = project_to_so3(mean of kept R) (the chordal L2 mean).
///
/// Region of the samples, as the paper measured it: the convex hull of the kept samples in Euler
/// ZYX coordinates (deg^3) and in translation (m^3), by qhull (baselines/convex_hull.hpp). Euler
/// yaw and roll live on circles: each sample's angles are unwrapped around the average pose's
/// angles, e = e_avg + wrap(e_i - e_avg), before hulling, so that samples straddling +-180 do not
/// span the whole circle. Membership of a pose (e.g. the ground truth) uses the same unwrapping.
/// Near pitch = +-90 Euler coordinates themselves jump (yaw and roll by 180 together); no
/// unwrapping can fix that, the volume there is not meaningful (see rotation/parameterization.hpp).
///
/// Randomness: std::mt19937_64 seeded by RansagOptions::seed; integers and reals are taken from
/// its raw 64-bit output (not through <random> distributions, whose algorithms differ between
/// standard libraries), so a seed gives the same samples on every platform.
#pragma once

#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <random>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "conformal_pose/baselines/convex_hull.hpp"
#include "conformal_pose/camera/pinhole.hpp"
#include "conformal_pose/core/common.hpp"
#include "conformal_pose/core/pose.hpp"
#include "conformal_pose/core/random.hpp"
#include "conformal_pose/keypoints/keypoint_region.hpp"
#include "conformal_pose/pnp/p3p.hpp"
#include "conformal_pose/rotation/euler_zyx.hpp"
#include "conformal_pose/rotation/so3.hpp"

namespace conformal_pose {

enum class RadiusSampling {
  Uniform,      ///< radius u r, u ~ U[0,1]: Yang & Pavone's choice (half the draws within r/2)
  AreaUniform,  ///< radius sqrt(u) r: uniform over the region (a quarter within r/2)
};

namespace detail {

/// [0, 1) with 53 random bits.
inline double unit_uniform(std::mt19937_64& rng) { return uniform01_from_bits(rng()); }

/// Uniform integer in [0, n), n < 2^32, by the multiply-shift of the top 32 bits (Lemire 2019
/// without the rejection step: bias below n / 2^32, i.e. < 3e-9 for N <= 10 keypoints).
inline std::size_t uniform_index(std::mt19937_64& rng, std::size_t n) {
  return static_cast<std::size_t>(((rng() >> 32) * static_cast<std::uint64_t>(n)) >> 32);
}

}  // namespace detail

/// A bounded keypoint region prepared for sampling and for fast membership tests.
class RegionSampler {
 public:
  RegionSampler() = default;
  explicit RegionSampler(const KeypointRegion<double>& region) {
    if (!region.bounded()) detail::throw_invalid("RANSAG needs bounded keypoint regions (the quantile is infinite)");
    center_ = region.center();
    const Eigen::Matrix2d& S = region.shape();
    // KeypointRegion's invariant (check_spd2) guarantees l11 > 0 for this factor.
    const detail::Cholesky2<double> L = detail::cholesky2(S);
    L_ << L.l00, 0.0, L.l10, L.l11;
    const double det = S(0, 0) * S(1, 1) - S(0, 1) * S(0, 1);
    i00_ = S(1, 1) / det;
    i01_ = -S(0, 1) / det;
    i11_ = S(0, 0) / det;
  }

  /// One point of the region: c + L rho (cos th, sin th), th ~ U[0, 2 pi), rho per `mode`.
  Eigen::Vector2d draw(std::mt19937_64& rng, RadiusSampling mode) const {
    const double u = detail::unit_uniform(rng);
    const double rho = mode == RadiusSampling::Uniform ? u : std::sqrt(u);
    const double th = 2.0 * Constants<double>::pi() * detail::unit_uniform(rng);
    const Eigen::Vector2d d(rho * std::cos(th), rho * std::sin(th));
    return center_ + L_ * d;
  }
  /// (x - c)^T S^-1 (x - c).
  double mahalanobis_squared(const Eigen::Vector2d& x) const {
    const double a = x(0) - center_(0), b = x(1) - center_(1);
    return i00_ * a * a + 2.0 * i01_ * a * b + i11_ * b * b;
  }
  bool contains(const Eigen::Vector2d& x) const { return mahalanobis_squared(x) <= 1.0; }
  const Eigen::Vector2d& center() const { return center_; }
  const Eigen::Matrix2d& cholesky() const { return L_; }

 private:
  Eigen::Vector2d center_ = Eigen::Vector2d::Zero();
  Eigen::Matrix2d L_ = Eigen::Matrix2d::Identity();
  double i00_ = 1.0, i01_ = 0.0, i11_ = 1.0;
};

struct RansagOptions {
  std::size_t trials = 5000;  ///< their example
  std::uint64_t seed = 0;
  RadiusSampling radius_sampling = RadiusSampling::Uniform;
  /// Keep every valid pose in RansagResult::samples (needed for the hulls of ransag_region).
  bool keep_samples = true;
};

enum class RansagStatus {
  Success,
  TooFewPoints,   ///< fewer than 3 keypoints: no P3P
  NoValidSample,  ///< no P3P solution satisfied all regions: no average pose
};

inline const char* to_string(RansagStatus s) {
  switch (s) {
    case RansagStatus::Success: return "success";
    case RansagStatus::TooFewPoints: return "too few points";
    case RansagStatus::NoValidSample: return "no valid sample";
  }
  return "unknown";
}

struct RansagResult {
  RansagStatus status = RansagStatus::NoValidSample;
  std::string message;                ///< empty on Success
  std::size_t trials = 0;             ///< P3P trials run
  std::size_t valid = 0;              ///< kept poses (a trial can contribute up to 4)
  std::size_t p3p_solutions = 0;      ///< positive-depth P3P solutions examined
  Pose<double> average;               ///< meaningful iff ok()
  std::vector<Pose<double>> samples;  ///< the kept poses, if RansagOptions::keep_samples
  bool ok() const { return status == RansagStatus::Success; }
};

namespace detail {

/// Under `pose`: every point in front of the camera and reprojecting into its region. Stops at the
/// first failure; the 3 sampled keypoints come last since they pass by construction.
inline bool ransag_consistent(const Pose<double>& pose, const PinholeCamera<double>& cam,
                              const std::vector<Eigen::Vector3d>& points, const std::vector<RegionSampler>& regions,
                              const std::vector<std::size_t>& order) {
  const double fx = cam.fx(), fy = cam.fy(), cx = cam.cx(), cy = cam.cy(), s = cam.skew();
  for (std::size_t m : order) {
    const Eigen::Vector3d p = pose.R * points[m] + pose.t;
    if (!(p(2) > 0.0)) return false;
    const double iz = 1.0 / p(2);
    const double x = p(0) * iz, y = p(1) * iz;
    if (!regions[m].contains(Eigen::Vector2d(fx * x + s * y + cx, fy * y + cy))) return false;
  }
  return true;
}

}  // namespace detail

/// RANSAG (see the file comment). `regions[n]` is keypoint n's region, `object_points[n]` its 3D
/// point (metres). Throws invalid_argument on mismatched sizes, non-finite points, unbounded regions
/// or 0 trials. Allocation: the per-call workspace (O(N)) and the kept-sample vector only.
inline RansagResult ransag(const PinholeCamera<double>& camera, const std::vector<Eigen::Vector3d>& object_points,
                           const KeypointRegions<double>& regions, const RansagOptions& options = {}) {
  const std::size_t N = object_points.size();
  if (regions.size() != N)
    detail::throw_invalid("ransag: region count does not match the " + detail::to_string(N) + " object points",
                          regions.size());
  if (options.trials == 0) detail::throw_invalid("ransag: trials must be positive", options.trials);
  for (std::size_t n = 0; n < N; ++n)
    if (!detail::all_finite(object_points[n]))
      detail::throw_invalid("ransag: object point " + detail::to_string(n) + " is not finite");
  RansagResult res;
  if (N < 3) {
    res.status = RansagStatus::TooFewPoints;
    res.message = "P3P needs 3 keypoints, got " + detail::to_string(N);
    return res;
  }
  std::vector<RegionSampler> samplers;
  samplers.reserve(N);
  for (const auto& r : regions) samplers.emplace_back(r);
  std::vector<std::size_t> order(N);

  std::mt19937_64 rng(options.seed);
  std::array<Eigen::Vector3d, 3> bearings, pts;
  std::array<Pose<double>, 4> solutions;
  Eigen::Matrix3d R_sum = Eigen::Matrix3d::Zero();
  Eigen::Vector3d t_sum = Eigen::Vector3d::Zero();
  for (std::size_t trial = 0; trial < options.trials; ++trial) {
    // Three distinct indices, each uniformly: i from N, j from the N-1 others, k from the N-2 others.
    const std::size_t i = detail::uniform_index(rng, N);
    std::size_t j = detail::uniform_index(rng, N - 1);
    if (j >= i) ++j;
    std::size_t k = detail::uniform_index(rng, N - 2);
    const std::size_t lo = i < j ? i : j, hi = i < j ? j : i;
    if (k >= lo) ++k;
    if (k >= hi) ++k;
    const std::size_t idx[3] = {i, j, k};
    for (std::size_t a = 0; a < 3; ++a) {
      const Eigen::Vector2d uv = samplers[idx[a]].draw(rng, options.radius_sampling);
      const Eigen::Vector2d xy = camera.unproject(uv);
      bearings[a] = Eigen::Vector3d(xy(0), xy(1), 1.0);  // solve_p3p normalises
      pts[a] = object_points[idx[a]];
    }
    const int n_sol = solve_p3p(bearings, pts, solutions);
    if (n_sol == 0) continue;
    // Check order: the N-3 other keypoints first (they are the ones that can fail).
    std::size_t w = 0;
    for (std::size_t m = 0; m < N; ++m)
      if (m != i && m != j && m != k) order[w++] = m;
    order[w++] = i;
    order[w++] = j;
    order[w++] = k;
    for (int s = 0; s < n_sol; ++s) {
      const Pose<double>& sol = solutions[static_cast<std::size_t>(s)];
      ++res.p3p_solutions;
      if (!detail::ransag_consistent(sol, camera, object_points, samplers, order)) continue;
      ++res.valid;
      R_sum += sol.R;
      t_sum += sol.t;
      if (options.keep_samples) res.samples.push_back(sol);
    }
  }
  res.trials = options.trials;
  if (res.valid == 0) {
    res.status = RansagStatus::NoValidSample;
    res.message = "no P3P solution of " + detail::to_string(res.trials) + " trials lies in all keypoint regions";
    return res;
  }
  const double inv = 1.0 / static_cast<double>(res.valid);
  res.average.R = project_to_so3(Eigen::Matrix3d(R_sum * inv));
  res.average.t = t_sum * inv;
  res.status = RansagStatus::Success;
  return res;
}

/// The region of RANSAG's samples: convex hulls in unwrapped Euler ZYX (deg) and translation (m).
struct RansagRegion {
  Eigen::Vector3d euler_center_deg = Eigen::Vector3d::Zero();  ///< Euler ZYX of the average pose
  ConvexHull3 rotation_hull;     ///< of the unwrapped Euler ZYX angles of the samples, deg
  ConvexHull3 translation_hull;  ///< of the sample translations, m

  bool ok() const { return rotation_hull.ok() && translation_hull.ok(); }
  /// deg^3; absent unless the rotation hull succeeded (at least 4 samples).
  std::optional<double> rotation_volume_deg3() const { return rotation_hull.volume; }
  /// m^3; absent unless the translation hull succeeded.
  std::optional<double> translation_volume_m3() const { return translation_hull.volume; }

  /// Euler ZYX of R unwrapped around the centre: the coordinates the rotation hull lives in.
  Eigen::Vector3d unwrapped_euler(const Eigen::Matrix3d& R) const {
    return euler_center_deg + euler_zyx_difference(Eigen::Vector3d(matrix_to_euler_zyx(R)), euler_center_deg);
  }
  bool contains_rotation(const Eigen::Matrix3d& R) const { return rotation_hull.contains(unwrapped_euler(R)); }
  bool contains_translation(const Eigen::Vector3d& t) const { return translation_hull.contains(t); }
  bool contains(const Pose<double>& p) const { return contains_rotation(p.R) && contains_translation(p.t); }
};

/// Hulls of `result.samples` (status TooFewPoints on both hulls when fewer than 4 were kept).
/// Throws invalid_argument when valid samples exist but were not kept (keep_samples = false).
inline RansagRegion ransag_region(const RansagResult& result) {
  if (result.samples.size() != result.valid)
    detail::throw_invalid("ransag_region: the samples were not kept (RansagOptions::keep_samples); valid",
                          result.valid);
  RansagRegion region;
  if (result.ok()) region.euler_center_deg = matrix_to_euler_zyx(result.average.R);
  std::vector<Eigen::Vector3d> euler, trans;
  euler.reserve(result.samples.size());
  trans.reserve(result.samples.size());
  for (const Pose<double>& p : result.samples) {
    euler.push_back(region.unwrapped_euler(p.R));
    trans.push_back(p.t);
  }
  region.rotation_hull = convex_hull(euler);
  region.translation_hull = convex_hull(trans);
  return region;
}

}  // namespace conformal_pose
