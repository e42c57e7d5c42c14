/// @file
/// Status codes shared by the PnP solvers (EPnP, P3P, Levenberg-Marquardt refinement).
#pragma once

namespace conformal_pose {

enum class PnpStatus {
  Success,
  TooFewPoints,       ///< fewer correspondences than the solver needs
  DegenerateGeometry, ///< collinear / coincident object points, or a rank-deficient system
  PointBehindCamera,  ///< a point has depth <= 0 under the solution
  NoConvergence,      ///< iteration limit reached with the gradient not small
  NonFiniteInput,     ///< NaN or inf in points, keypoints, weights or the initial pose
  NotRun,             ///< the stage did not run (an earlier stage failed, or nothing was asked)
};

inline const char* to_string(PnpStatus s) {
  switch (s) {
    case PnpStatus::Success: return "success";
    case PnpStatus::TooFewPoints: return "too few points";
    case PnpStatus::DegenerateGeometry: return "degenerate geometry";
    case PnpStatus::PointBehindCamera: return "point behind camera";
    case PnpStatus::NoConvergence: return "no convergence";
    case PnpStatus::NonFiniteInput: return "non-finite input";
    case PnpStatus::NotRun: return "not run";
  }
  return "unknown";
}

}  // namespace conformal_pose
