/// @file
/// Volume and membership of the convex hull of 3D points through qhull's reentrant C API (baselines only).
///
/// Why qhull (docs/design.md 2.9): the sampling baseline's region is the convex hull of its samples,
/// and a home-made hull would be the weakest link of the comparison. Each call owns its qhT, so
/// concurrent calls on different threads are safe (thread-compatible); all qhull memory is released
/// before returning, on success and on failure alike (qh_freeqhull + qh_memfreeshort).
///
/// Options: "qhull FA Qt" (area/volume, triangulated output). A flat or otherwise degenerate set
/// (coplanar or collinear points, the initial simplex is flat) makes qhull fail; we then retry with
/// "qhull FA QJ": joggled input, whose hull is a sliver of volume ~0 (of the order of the joggle,
/// about 1e-11 of the coordinates). Only when the joggled run fails too is the status Degenerate.
///
/// Not part of the core library: include it only from the baselines, tests, benches and the CLI
/// (CMake target conformal_pose::baselines, which links Qhull::qhull_r). qhull's headers define
/// C macros (True, False, FORALLfacets, ...), another reason to keep them out of the core.
#pragma once

#include <cmath>
#include <cstddef>
#include <cstdio>
#include <limits>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include <libqhull_r/qhull_ra.h>

#include "conformal_pose/core/common.hpp"

namespace conformal_pose {

enum class HullStatus {
  Success,
  TooFewPoints,  ///< fewer than 4 points: no 3D hull, no volume
  Degenerate,    ///< qhull failed even on joggled input (e.g. all points identical)
};

inline const char* to_string(HullStatus s) {
  switch (s) {
    case HullStatus::Success: return "success";
    case HullStatus::TooFewPoints: return "too few points";
    case HullStatus::Degenerate: return "degenerate";
  }
  return "unknown";
}

/// The hull of a 3D point set: volume and the facet hyperplanes for membership.
struct ConvexHull3 {
  HullStatus status = HullStatus::TooFewPoints;
  std::string message;                 ///< empty on Success
  std::optional<double> volume;        ///< set iff ok(); in the points' units cubed
  bool joggled = false;                ///< the "QJ" retry was needed (flat or degenerate set)
  /// One row per facet, (n, d) with n the unit outward normal: inside means n . x + d <= 0.
  std::vector<Eigen::Vector4d> planes;
  std::size_t vertex_count = 0;        ///< hull vertices reported by qhull
  double extent = 0.0;                 ///< largest side of the points' bounding box

  bool ok() const { return status == HullStatus::Success; }

  /// Largest signed distance of x to the facet planes (<= 0 inside); +inf when !ok().
  double max_plane_distance(const Eigen::Vector3d& x) const {
    if (!ok()) return std::numeric_limits<double>::infinity();
    double worst = -std::numeric_limits<double>::infinity();
    for (const Eigen::Vector4d& p : planes) {
      const double d = p.head<3>().dot(x) + p(3);
      if (d > worst) worst = d;
    }
    return worst;
  }
  /// x inside the hull or within `tolerance` (absolute, the points' units) of it; false when !ok().
  bool contains(const Eigen::Vector3d& x, double tolerance) const {
    if (!ok()) return false;
    for (const Eigen::Vector4d& p : planes)
      if (p.head<3>().dot(x) + p(3) > tolerance) return false;
    return true;
  }
  /// Default tolerance 1e-9 * extent: far above qhull's rounding (~1e-15 relative) and the
  /// joggle (~1e-11 relative), far below any meaningful distance.
  bool contains(const Eigen::Vector3d& x) const { return contains(x, default_tolerance()); }
  double default_tolerance() const { return 1e-9 * extent; }
};

namespace detail {

/// Closes a FILE* on scope exit.
struct FileCloser {
  void operator()(std::FILE* f) const {
    if (f) std::fclose(f);
  }
};

/// One qhull run on `coords` (3 x n, column-major doubles). Fills planes/volume on success;
/// returns qhull's exit code. The qhT is created and destroyed here, whatever happens.
inline int qhull_run(std::vector<double>& coords, int n, const char* options, std::FILE* err, ConvexHull3& out) {
  const auto qh_owner = std::make_unique<qhT>();
  qhT* qh = qh_owner.get();
  qh_zero(qh, err);
  std::string cmd(options);  // qh_new_qhull wants a mutable char*
  const int exitcode = qh_new_qhull(qh, 3, n, coords.data(), False, &cmd[0], nullptr, err);
  if (exitcode == 0) {
    if (!qh->hasAreaVolume) qh_getarea(qh, qh->facet_list);
    out.volume = qh->totvol;
    out.planes.clear();
    out.planes.reserve(static_cast<std::size_t>(qh->num_facets));
    facetT* facet = nullptr;
    FORALLfacets {
      out.planes.emplace_back(facet->normal[0], facet->normal[1], facet->normal[2], facet->offset);
    }
    out.vertex_count = static_cast<std::size_t>(qh->num_vertices);
  }
  qh_freeqhull(qh, !qh_ALL);
  int curlong = 0, totlong = 0;
  qh_memfreeshort(qh, &curlong, &totlong);
  CONFORMAL_POSE_ASSERT(curlong == 0 && totlong == 0);  // qhull reports memory it did not free
  return exitcode;
}

}  // namespace detail

/// Convex hull of `n` points. Throws invalid_argument on a non-finite point; fewer than 4 points
/// is TooFewPoints (no volume); see the file comment for flat sets.
inline ConvexHull3 convex_hull(const Eigen::Vector3d* points, std::size_t n) {
  ConvexHull3 out;
  for (std::size_t i = 0; i < n; ++i)
    if (!detail::all_finite(points[i])) detail::throw_invalid("convex_hull: point " + detail::to_string(i) + " is not finite");
  if (n < 4) {
    out.status = HullStatus::TooFewPoints;
    out.message = "a 3D hull needs at least 4 points, got " + detail::to_string(n);
    return out;
  }
  if (n > static_cast<std::size_t>(std::numeric_limits<int>::max()))
    detail::throw_invalid("convex_hull: too many points for qhull", n);
  std::vector<double> coords(3 * n);
  Eigen::Vector3d lo = points[0], hi = points[0];
  for (std::size_t i = 0; i < n; ++i) {
    for (int k = 0; k < 3; ++k) coords[3 * i + static_cast<std::size_t>(k)] = points[i](k);
    lo = lo.cwiseMin(points[i]);
    hi = hi.cwiseMax(points[i]);
  }
  out.extent = (hi - lo).maxCoeff();

  // qhull prints its diagnostics (e.g. "initial simplex is flat") to errfile; we report a status.
  const std::unique_ptr<std::FILE, detail::FileCloser> devnull(std::fopen("/dev/null", "w"));
  std::FILE* err = devnull ? devnull.get() : nullptr;
  if (!err) detail::throw_invalid("convex_hull: cannot open /dev/null to silence qhull");

  static const bool lib_ok = [] {
    QHULL_LIB_CHECK  // aborts on a header/library mismatch instead of corrupting memory
    return true;
  }();
  (void)lib_ok;

  const int n_int = static_cast<int>(n);
  int code = detail::qhull_run(coords, n_int, "qhull FA Qt", err, out);
  if (code != 0) {
    // Some qhull options rescale or project the input array in place; none of ours should, but
    // the retry must not depend on that.
    for (std::size_t i = 0; i < n; ++i)
      for (int k = 0; k < 3; ++k) coords[3 * i + static_cast<std::size_t>(k)] = points[i](k);
    out.joggled = true;
    code = detail::qhull_run(coords, n_int, "qhull FA QJ", err, out);
  }
  if (code != 0 || !out.volume || !std::isfinite(*out.volume)) {
    out.status = HullStatus::Degenerate;
    out.volume.reset();
    out.planes.clear();
    out.vertex_count = 0;
    out.message = "qhull failed on the joggled input too (exit code " + detail::to_string(code) + ")";
    return out;
  }
  out.status = HullStatus::Success;
  return out;
}

inline ConvexHull3 convex_hull(const std::vector<Eigen::Vector3d>& points) {
  return convex_hull(points.data(), points.size());
}

}  // namespace conformal_pose
