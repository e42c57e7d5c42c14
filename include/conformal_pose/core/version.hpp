/// @file
/// The library's version: the one place it is written. CMakeLists.txt reads these three numbers
/// into project(VERSION), and the front ends print them (conformal-pose --version).
///
/// Read next: `conformal_pose.hpp` (the umbrella header: the whole deterministic pipeline; the
/// baselines, the replicas and testing/ are included separately).
#pragma once

/// MAJOR part of the version; test the three parts in `#if` to require a release.
#define CONFORMAL_POSE_VERSION_MAJOR 0
/// MINOR part of the version.
#define CONFORMAL_POSE_VERSION_MINOR 1
/// PATCH part of the version.
#define CONFORMAL_POSE_VERSION_PATCH 0

/// Internal: stringizes its argument as written (`#x`).
#define CONFORMAL_POSE_DETAIL_STR(x) #x
/// Internal: stringizes its argument after macro expansion (the version numbers' digits).
#define CONFORMAL_POSE_DETAIL_XSTR(x) CONFORMAL_POSE_DETAIL_STR(x)
/// "MAJOR.MINOR.PATCH"
#define CONFORMAL_POSE_VERSION_STRING                                                                     \
  CONFORMAL_POSE_DETAIL_XSTR(CONFORMAL_POSE_VERSION_MAJOR) "." CONFORMAL_POSE_DETAIL_XSTR(               \
      CONFORMAL_POSE_VERSION_MINOR) "." CONFORMAL_POSE_DETAIL_XSTR(CONFORMAL_POSE_VERSION_PATCH)

namespace conformal_pose {
/// "MAJOR.MINOR.PATCH" of the headers in use.
inline constexpr const char* kVersion = CONFORMAL_POSE_VERSION_STRING;
}  // namespace conformal_pose
