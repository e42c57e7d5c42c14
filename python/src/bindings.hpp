// The concerns of the Python module conformal_pose._core, one file each, registered by module.cpp:
// calibration.cpp (calibrate_keypoints, ConformalQuantile, PoseScaleCalibration), estimator.cpp
// (PoseEstimator), symmetry.cpp (SymmetryGroup, pose_errors), pnp_batch.cpp (raw correspondences)
// metrics.cpp (heatmaps, membership, the paper's metrics) and picture.cpp (instance_svg). arrays.hpp converts arrays, options.hpp reads names and calibrations,
// batch_output.hpp packs a batch's results, typing.hpp names the Python types of arguments and results
// (conformal_pose/_core.pyi). Public library API only: nothing calls conformal_pose::detail.
#pragma once

#include <pybind11/pybind11.h>

namespace cp_py {

namespace py = pybind11;

void bind_calibration(py::module_& m);
void bind_estimator(py::module_& m);
void bind_pnp_batch(py::module_& m);
void bind_metrics(py::module_& m);
void bind_symmetry(py::module_& m);
void bind_picture(py::module_& m);

}  // namespace cp_py
