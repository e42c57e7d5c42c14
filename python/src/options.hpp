// The bindings' names and options: the library's lists and dispatchers (pipeline/front_end.hpp),
// the keypoint quantile argument and the region options of a rule from a pose calibration. A bad
// name or value raises ValueError (InvalidArgument) naming the argument, as the CLI names its option.
#pragma once

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <cmath>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include <conformal_pose/calibration/conformal_quantile.hpp>
#include <conformal_pose/pipeline/front_end.hpp>

#include "arrays.hpp"
#include "calibration.hpp"

namespace cp_py {

inline double check_epsilon_arg(double eps) {
  if (!(eps > 0.0 && eps < 1.0)) value_error("epsilon: must lie in (0, 1), got " + std::to_string(eps));
  return eps;
}

/// The `pose_jacobian` flag, or its deprecated spelling `tangent_jacobian` (one release, with a
/// DeprecationWarning; CHANGELOG.md). Both given and different is an error.
inline bool pose_jacobian_flag(bool pose_jacobian, const py::object& tangent_jacobian) {
  if (tangent_jacobian.is_none()) return pose_jacobian;
  if (PyErr_WarnEx(PyExc_DeprecationWarning, "tangent_jacobian is deprecated: use pose_jacobian", 1) != 0)
    throw py::error_already_set();
  const bool old = tangent_jacobian.cast<bool>();
  if (pose_jacobian && !old) value_error("pose_jacobian and tangent_jacobian (deprecated) disagree");
  return pose_jacobian || old;
}

// Names: the library's lists (pipeline/front_end.hpp); a bad name raises InvalidArgument (a ValueError).
inline cp::QuantileRule rule_from(const std::string& r) { return cp::from_string<cp::QuantileRule>(r, "rule"); }

template <class F>
auto with_score(const std::string& name, F&& f) {
  return cp::with_score(name, "score", f);
}

template <class F>
auto with_rotation(const std::string& name, F&& f) {
  return cp::with_chart(name, "rotation", f);
}

/// Calls f(loss) for `loss` and the keyword arguments of the loss parameters (huber_delta, ...; None
/// when not given): a parameter of another loss is an error naming it.
template <class F>
auto with_loss(const std::string& loss, const py::dict& parameters, F&& f) {
  const auto given = [&](const std::string& key) -> std::optional<double> {
    if (!parameters.contains(key) || parameters[key.c_str()].is_none()) return std::nullopt;
    return parameters[key.c_str()].cast<double>();
  };
  return cp::with_loss(loss, "loss", cp::loss_parameter(loss, "", "_", given), "", "_", f);
}

/// The loss parameter keyword arguments of the bindings as a dict for with_loss. The bindings name
/// them one by one (huber_delta=None, cauchy_scale=None); check_loss_parameter_names() refuses to
/// load the module when that list and the library's differ.
inline const std::vector<std::string> kLossParameterNames{"huber_delta", "cauchy_scale"};
inline py::dict loss_parameters(const py::object& huber_delta, const py::object& cauchy_scale) {
  py::dict d;
  d["huber_delta"] = huber_delta;
  d["cauchy_scale"] = cauchy_scale;
  return d;
}
inline void check_loss_parameter_names() {
  std::vector<std::string> keys;
  for (const cp::LossParameterSpec& p : cp::loss_parameter_specs("_")) keys.push_back(p.key);
  if (keys != kLossParameterNames)
    throw std::logic_error("conformal_pose._core: the bindings' loss parameters are not the library's (" +
                           cp::join_names(keys, ", ") + "): bind the new one");
}

// ---------------------------------------------------------------------------------------------
// Keypoint quantile arguments.

struct KeypointQuantile {
  std::string score;
  double q;
};

/// `quantile` (not None): the result of calibrate_keypoints (its score; `score_arg` must agree) or a
/// positive float (inf allowed) with `score_arg` or the Mahalanobis score.
inline KeypointQuantile keypoint_quantile(const py::object& quantile, const py::object& score_arg) {
  if (py::isinstance<ConformalQuantile>(quantile)) {
    const auto& c = quantile.cast<const ConformalQuantile&>();
    if (!score_arg.is_none() && score_arg.cast<std::string>() != c.score)
      value_error("score: '" + score_arg.cast<std::string>() + "' does not match the calibration's score '" + c.score + "'");
    return {c.score, c.quantile};
  }
  const double q = quantile.cast<double>();
  if (std::isnan(q) || !(q > 0.0)) value_error("quantile: must be positive (inf allowed), got " + std::to_string(q));
  return {score_arg.is_none() ? std::string("mahalanobis") : score_arg.cast<std::string>(), q};
}

// ---------------------------------------------------------------------------------------------
// Region rules.


/// The region options of rule `region` with the scales the calibrated rules take from
/// `pose_calibration`: the result of calibrate_pose, or a dict with the keys of `conformal-pose
/// calibrate-pose` (None = inf). The library's region_options reads both through the same keys, with
/// the CLI's errors under "pose_calibration: "; a calibration of another chart is refused.
inline cp::PoseRegionOptions region_options_from(const std::string& region, const py::object& pose_calibration,
                                          const std::string& rotation) {
  const cp::RegionRule rule = cp::from_string<cp::RegionRule>(region, "region");
  if (!cp::is_calibrated(rule)) {
    if (!pose_calibration.is_none())
      value_error("pose_calibration: only with region=" + cp::join_names(cp::calibrated_rule_names()));
    return cp::region_options(rule, {});
  }
  if (pose_calibration.is_none())
    value_error("pose_calibration: required with region='" + region + "' (see calibrate_pose)");
  const auto number = [](const py::handle& v, const std::string& what) {
    if (v.is_none()) return kInf;
    try {
      return v.cast<double>();
    } catch (const py::cast_error&) {
      value_error("pose_calibration: " + what + ": expected a number or None");
    }
  };
  cp::CalibrationLookup lookup;
  std::string chart;
  if (py::isinstance<PoseScaleCalibration>(pose_calibration)) {
    const auto& c = pose_calibration.cast<const PoseScaleCalibration&>();
    chart = c.rotation;
    lookup = [&c](const char* key) -> std::optional<std::vector<double>> { return c.field(key).values; };
  } else if (py::isinstance<py::dict>(pose_calibration)) {
    const py::dict d = pose_calibration.cast<py::dict>();
    if (d.contains("rotation")) chart = py::str(d["rotation"]);
    lookup = [d, number](const char* key) -> std::optional<std::vector<double>> {
      if (!d.contains(key)) return std::nullopt;
      const py::object v = d[key];
      if (py::isinstance<py::str>(v) || !py::isinstance<py::sequence>(v)) return std::vector<double>{number(v, key)};
      const py::sequence q = v.cast<py::sequence>();
      std::vector<double> out;
      for (std::size_t i = 0; i < py::len(q); ++i) out.push_back(number(q[i], std::string(key) + "[" + std::to_string(i) + "]"));
      return out;
    };
  } else {
    value_error("pose_calibration: expected the result of calibrate_pose or a dict");
  }
  try {
    cp::check_calibration_chart(chart, rotation);
    return cp::region_options(rule, lookup);
  } catch (const cp::invalid_argument& e) {
    value_error(std::string("pose_calibration: ") + e.what());
  }
}

}  // namespace cp_py
