/// @file
/// The library's version: the one place it is written. CMakeLists.txt reads these three numbers
/// into project(VERSION), and the front ends print them (conformal-pose --version).
#pragma once

#define CONFORMAL_POSE_VERSION_MAJOR 0
#define CONFORMAL_POSE_VERSION_MINOR 1
#define CONFORMAL_POSE_VERSION_PATCH 0

#define CONFORMAL_POSE_DETAIL_STR(x) #x
#define CONFORMAL_POSE_DETAIL_XSTR(x) CONFORMAL_POSE_DETAIL_STR(x)
/// "MAJOR.MINOR.PATCH"
#define CONFORMAL_POSE_VERSION_STRING                                                                     \
  CONFORMAL_POSE_DETAIL_XSTR(CONFORMAL_POSE_VERSION_MAJOR) "." CONFORMAL_POSE_DETAIL_XSTR(               \
      CONFORMAL_POSE_VERSION_MINOR) "." CONFORMAL_POSE_DETAIL_XSTR(CONFORMAL_POSE_VERSION_PATCH)

namespace conformal_pose {
/// "MAJOR.MINOR.PATCH" of the headers in use.
inline constexpr const char* kVersion = CONFORMAL_POSE_VERSION_STRING;
}  // namespace conformal_pose
