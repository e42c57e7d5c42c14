/// @file
/// Status codes shared by the PnP solvers (EPnP, P3P, Levenberg-Marquardt refinement).
///
/// Read next: `pnp/epnp.hpp` (the closed-form initial pose), `pnp/refine.hpp` (the refinement
/// that reports these codes in RefineResult).
#pragma once

namespace conformal_pose {

/// Outcome of a PnP stage (EpnpResult::status, RefineResult::status). Only Success carries a usable
/// pose; every other value says why there is none.
enum class PnpStatus {
  Success,            ///< a pose was found (refinement: converged)
  TooFewPoints,       ///< fewer correspondences than the solver needs
  DegenerateGeometry, ///< collinear / coincident object points, or a rank-deficient system
  PointBehindCamera,  ///< a point has depth <= 0 under the solution
  NoConvergence,      ///< iteration limit reached with the gradient not small
  NonFiniteInput,     ///< NaN or inf in points, keypoints, weights or the initial pose
  NotRun,             ///< the stage did not run (an earlier stage failed, or nothing was asked)
};

/// Lower-case human-readable name of a status, for logs and error messages.
/// @param s the status.
/// @return a static string such as "too few points"; "unknown" for a value outside the enum.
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
