/// @file
/// The PoseConformal calibration loop over an estimator (docs/design.md 2.8): for every calibration
/// instance, the estimate from its predictions, the Unit-rule region in chart Param (the shapes), and
/// the true pose error; then the exact conformal quantile per block (calibration/pose_scale_calibration.hpp).
/// A failed instance scores +inf: conservative, and it keeps the ranks exchangeable.
///
/// Read next: `calibration/pose_scale_calibration.hpp` (the records and the quantiles) and
/// `pipeline/batch.hpp` (pose_calibration_records_batch: the same loop on a thread pool).
#pragma once

#include <cstddef>
#include <vector>

#include "conformal_pose/calibration/pose_scale_calibration.hpp"
#include "conformal_pose/core/common.hpp"
#include "conformal_pose/core/pose.hpp"
#include "conformal_pose/keypoints/keypoint_gaussian.hpp"
#include "conformal_pose/keypoints/keypoint_region.hpp"
#include "conformal_pose/pipeline/pose_estimator.hpp"
#include "conformal_pose/propagation/pose_region.hpp"

namespace conformal_pose {

/// The record of one solved calibration instance in chart Param (invalid unless the solution and
/// its region succeeded).
/// @tparam Param rotation chart the record's shapes and errors are in (Tangent, EulerZYX, AxisAngle).
/// @param solution the estimator's solution for the instance.
/// @param regions the instance's N keypoint regions (px^2), the shapes' source.
/// @param pose_gt the instance's true pose.
/// @param symmetries the object's symmetry group: the record then also holds the errors against the
///   other equivalents pose_gt * S (make_pose_calibration_record with a group); the identity alone
///   (the default) gives the plain record.
/// @return the Unit-rule shapes and the true errors (rotation in chart degrees, translation in m);
///   a record with valid = false when the solve failed or its Unit-rule region is not Success.
template <class Param>
PoseCalibrationRecord pose_calibration_record(const PoseSolution& solution, const KeypointRegions<double>& regions,
                                              const Pose<double>& pose_gt,
                                              const SymmetryGroup& symmetries = SymmetryGroup()) {
  if (!solution.ift.ok()) return PoseCalibrationRecord{};
  return make_pose_calibration_record(make_pose_region<Param>(solution, regions), pose_gt, symmetries);
}

/// One estimate per instance (predictions[i] with keypoint regions regions[i] and truth poses_gt[i]).
/// @tparam Param rotation chart of the records.
/// @tparam Estimator a PoseEstimator (anything with estimate(predictions) returning a PoseSolution).
/// @param estimator the estimator, reused for every instance (its solution is overwritten).
/// @param predictions M instances of N keypoint predictions each.
/// @param regions M instances of N calibrated keypoint regions.
/// @param poses_gt M true poses.
/// @param symmetries the object's symmetry group: the records then hold the errors against every
///   equivalent poses_gt[i] * S; the identity alone (the default) gives the plain records.
/// @return M records, in instance order; failed instances give invalid records (+inf scores).
/// @throws invalid_argument when the three sizes differ, or for bad input to the estimator.
template <class Param, class Estimator>
std::vector<PoseCalibrationRecord> pose_calibration_records(Estimator& estimator,
                                                            const std::vector<KeypointPrediction<double>>& predictions,
                                                            const std::vector<KeypointRegions<double>>& regions,
                                                            const std::vector<Pose<double>>& poses_gt,
                                                            const SymmetryGroup& symmetries = SymmetryGroup()) {
  if (regions.size() != predictions.size() || poses_gt.size() != predictions.size())
    detail::throw_invalid("pose calibration: predictions, regions and poses_gt differ in size (" +
                              detail::to_string(predictions.size()) + ", " + detail::to_string(regions.size()) + ", " +
                              detail::to_string(poses_gt.size()) + ")");
  std::vector<PoseCalibrationRecord> records;
  records.reserve(predictions.size());
  for (std::size_t i = 0; i < predictions.size(); ++i) {
    const PoseSolution& s = estimator.estimate(predictions[i]);
    records.push_back(pose_calibration_record<Param>(s, regions[i], poses_gt[i], symmetries));
  }
  return records;
}

/// c_R, c_t for chart Param from a calibration set (see pose_calibration_records).
/// @tparam Param rotation chart the scales hold in (a calibration is only valid in its chart).
/// @tparam Estimator a PoseEstimator.
/// @param estimator the estimator, reused for every instance.
/// @param predictions M instances of N keypoint predictions.
/// @param regions M instances of N keypoint regions.
/// @param poses_gt M true poses.
/// @param epsilon error rate in (0, 1), else invalid_argument (checked before any solve).
/// @param rule rank rule of every quantile.
/// @param symmetries the object's symmetry group: every score the min over the equivalents
///   (rotation/symmetry.hpp); the identity alone (the default) gives the plain scales.
/// @return per-block scales c_R, c_t plus the Joint and JointProduct results (see
///   calibrate_pose_scales(records, epsilon, rule)).
/// @throws invalid_argument for eps outside (0, 1), an empty set, sizes that differ, or bad input
///   to the estimator.
template <class Param, class Estimator>
PoseScaleCalibration calibrate_pose_scales(Estimator& estimator, const std::vector<KeypointPrediction<double>>& predictions,
                                           const std::vector<KeypointRegions<double>>& regions,
                                           const std::vector<Pose<double>>& poses_gt, double epsilon,
                                           QuantileRule rule = QuantileRule::Exact,
                                           const SymmetryGroup& symmetries = SymmetryGroup()) {
  check_epsilon(epsilon);
  return calibrate_pose_scales(pose_calibration_records<Param>(estimator, predictions, regions, poses_gt, symmetries),
                               epsilon, rule);
}

}  // namespace conformal_pose
