/// @file
/// The seed paper's own results for its method (`paper-unit`: the paper-det balls and the Unit rule) at
/// eps = 0.1 on real detections, which the replicas' detector models are fitted to (replica.hpp) and
/// which the evaluation prints next to the replica's figures.
///
/// Source: Wang et al., "Deterministic Object Pose Confidence Region Estimation", ICCV 2025, Table 3
/// (eta_t, eta_R, column "Ours"), Table 4 (V_t, V_R and their Out counts, column "Ours") and the
/// supplement's per-object Acc table (column "Ours"; its mean and SPEED rows are Table 2a's). The paper
/// numbers the LM-O objects 1..8 in the order of BOP ids 1 5 6 8 9 10 11 12, kLmoObjects' order.
#pragma once

#include <cstddef>

namespace conformal_pose {
namespace evaluation {

/// One row of the paper's Tables 3 and 4 for its own method.
struct PaperResult {
  int object_id;         ///< BOP id (LM-O) or 0 (SPEED's Tango)
  const char* name;      ///< the replica split's object name ("tango" for SPEED)
  double acc_pct;        ///< Acc: mean reprojection error under 5 px, %
  double eta_t_pct;      ///< Table 3: translation coverage, %
  double eta_R_pct;      ///< Table 3: rotation coverage (Euler ZYX), %
  double V_t_1em3m3;     ///< Table 4: mean in-threshold translation volume, 1e-3 m^3
  std::size_t out_t;     ///< Table 4: translation regions over 1 m^3, of 1214 test images
  double V_R_1e3deg3;    ///< Table 4: mean in-threshold rotation volume, 1e3 deg^3
  std::size_t out_R;     ///< Table 4: rotation regions over 90^3 deg^3
};

/// LM-O, per object in kLmoObjects' order.
inline constexpr PaperResult kPaperUnitLmo[8] = {
    {1, "ape", 76.78, 70.52, 91.26, 0.9, 0, 28.96, 69},       {5, "can", 91.96, 88.73, 89.98, 0.7, 0, 9.9, 9},
    {6, "cat", 90.11, 77.28, 87.55, 2.8, 3, 50.7, 113},       {8, "driller", 89.29, 85.09, 96.62, 1.5, 0, 6.5, 12},
    {9, "duck", 84.39, 97.18, 79.70, 0.4, 0, 52.8, 43},       {10, "eggbox", 6.85, 98.36, 1.46, 57.6, 11, 514.4, 1055},
    {11, "glue", 69.83, 79.73, 87.76, 4.8, 0, 62.9, 98},      {12, "holepuncher", 86.44, 69.01, 86.94, 0.03, 0, 4.6, 3}};

/// LM-O, the paper's mean row (unweighted over the 8 objects; Out: the mean count).
inline constexpr PaperResult kPaperUnitLmoMean = {-1, "mean", 74.45, 83.24, 77.66, 8.6, 2, 91.3, 175};

/// SPEED (Tango, the paper's sixfold cross-validation).
inline constexpr PaperResult kPaperUnitSpeed = {0, "tango", 97.09, 86.69, 88.81, 0.7, 0, 0.2, 0};

}  // namespace evaluation
}  // namespace conformal_pose
