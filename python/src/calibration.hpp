// The calibration objects of the bindings: ConformalQuantile (calibrate_keypoints' result) and
// PoseScaleCalibration (PoseEstimator.calibrate_pose's), whose entries are the library's description of a
// pose calibration (pipeline/front_end.hpp).
#pragma once

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <cstddef>
#include <stdexcept>
#include <string>
#include <vector>

#include <conformal_pose/calibration/pose_scale_calibration.hpp>
#include <conformal_pose/pipeline/front_end.hpp>

#include "arrays.hpp"

namespace cp_py {

struct ConformalQuantile {
  double epsilon = 0.1;
  std::string score, rule;
  std::size_t n = 0, rank = 0;
  double quantile = kInf;
  bool finite = false;
  double coverage_lower = 0.0, coverage_upper = 1.0;
  py::array_t<double> scores;
};

/// A pose calibration: the library's entries (pipeline/front_end.hpp: pose_calibration_fields), which
/// become its attributes and its dict, and the chart and score it holds for.
struct PoseScaleCalibration {
  std::vector<cp::CalibrationField> fields = cp::pose_calibration_fields(cp::PoseScaleCalibration{});
  std::string rotation, score;

  const cp::CalibrationField& field(const std::string& key) const {
    for (const cp::CalibrationField& f : fields)
      if (key == f.key) return f;
    throw std::logic_error("PoseScaleCalibration: no entry " + key);
  }
};

/// One entry as Python sees it: float (inf where not finite), a pair as a tuple, int, bool.
inline py::object field_value(const cp::CalibrationField& f) {
  switch (f.kind) {
    case cp::FieldKind::Pair: return py::make_tuple(f.values[0], f.values[1]);
    case cp::FieldKind::Count: return py::int_(static_cast<std::size_t>(f.values[0]));
    case cp::FieldKind::Flag: return py::bool_(f.values[0] != 0.0);
    case cp::FieldKind::Scale:
    case cp::FieldKind::Number: break;
  }
  return py::float_(f.values[0]);
}

}  // namespace cp_py
