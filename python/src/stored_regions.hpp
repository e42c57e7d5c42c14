// The pose regions of an estimate() result read back item by item, as the library's stored_pose_region
// (propagation/pose_region.hpp), for pose_region_contains and instance_svg.
#pragma once

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <string>

#include <Eigen/Core>

#include <conformal_pose/core/pose.hpp>
#include <conformal_pose/propagation/pose_region.hpp>

#include "arrays.hpp"
#include "typing.hpp"

namespace cp_py {

class StoredRegions {
 public:
  /// Reads the keys of `result` (ValueError naming a missing or misshapen one). Without
  /// `require_regions`, a result without regions (pnp_batch without a quantile) has_regions() false.
  explicit StoredRegions(const PoseResult& result, bool require_regions = true) {
    for (const char* k : {"R", "t_m", "ok", "rotation"})
      if (!result.contains(k)) missing(k);
    rotation = result["rotation"].cast<std::string>();
    R_ = as_array(result["R"], "result['R']", 3);
    B = R_.shape(0);
    t_ = as_array(result["t_m"], "result['t_m']", 2);
    ok_ = py::array_t<bool, py::array::c_style | py::array::forcecast>::ensure(result["ok"]);
    has_regions_ = require_regions || result.contains("rotation_shape");
    if (!has_regions_) return;
    for (const char* k : {"rotation_center", "rotation_shape", "rotation_scale", "translation_shape", "translation_scale"})
      if (!result.contains(k)) missing(k);
    rs_ = as_array(result["rotation_shape"], "result['rotation_shape']", 3);
    rsc_ = as_array(result["rotation_scale"], "result['rotation_scale']", 1);
    ts_ = as_array(result["translation_shape"], "result['translation_shape']", 3);
    tsc_ = as_array(result["translation_scale"], "result['translation_scale']", 1);
    if (result.contains("region_status")) status_ = result["region_status"];
    // For the Joint rule the 6-D ellipsoid (its blocks being the shadows).
    joint = result.contains("region") && !result["region"].is_none() && result["region"].cast<std::string>() == "joint";
    if (joint) {
      for (const char* k : {"joint_shape", "joint_scale"})
        if (!result.contains(k)) missing(k);
      js_ = as_array(result["joint_shape"], "result['joint_shape']", 3);
      check_shape(js_, "result['joint_shape']", {B, 6, 6}, "[B, 6, 6]");
      jsc_ = as_array(result["joint_scale"], "result['joint_scale']", 1);
      check_shape(jsc_, "result['joint_scale']", {B}, "[B]");
    }
  }

  /// Whether item i's pose succeeded.
  bool ok(py::ssize_t i) const { return ok_.at(i); }
  /// Whether the result holds regions.
  bool has_regions() const { return has_regions_; }
  /// Whether item i has a region, bounded ("success") or all of R^3 ("unbounded", stored with
  /// infinite scales), when the result says (else: ok(i)).
  bool region_made(py::ssize_t i) const {
    if (!has_regions_ || !ok(i)) return false;
    if (status_.is_none()) return true;
    const std::string s = py::str(status_[py::int_(i)]).cast<std::string>();
    return s == "success" || s == "unbounded";
  }
  cp::Pose<double> estimate(py::ssize_t i) const {
    return cp::Pose<double>{Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(R_.data() + 9 * i),
                            Eigen::Vector3d(t_.data()[3 * i], t_.data()[3 * i + 1], t_.data()[3 * i + 2])};
  }
  /// Whether item i's region is all of R^3 (region_status "unbounded").
  bool unbounded(py::ssize_t i) const {
    return !status_.is_none() && py::str(status_[py::int_(i)]).cast<std::string>() == "unbounded";
  }
  /// Item i's region in chart Param (the result's own chart), status Success.
  template <class Param>
  cp::PoseRegion<Param> region(py::ssize_t i) const {
    cp::Ellipsoid3 er, et;
    er.shape = Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(rs_.data() + 9 * i);
    er.scale = rsc_.at(i);
    et.shape = Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(ts_.data() + 9 * i);
    et.scale = tsc_.at(i);
    cp::Ellipsoid6 e;
    if (joint) {
      e.shape = Eigen::Map<const Eigen::Matrix<double, 6, 6, Eigen::RowMajor>>(js_.data() + 36 * i);
      e.scale = jsc_.at(i);
    }
    return cp::stored_pose_region<Param>(joint ? cp::RegionRule::Joint : cp::RegionRule::Unit, estimate(i), er, et, e);
  }

  py::ssize_t B = 0;
  std::string rotation;
  bool joint = false;

 private:
  [[noreturn]] static void missing(const char* k) {
    value_error(std::string("result: missing key '") + k + "' (pass the dict estimate() returned)");
  }
  Array R_, t_, rs_, rsc_, ts_, tsc_, js_, jsc_;
  py::array_t<bool, py::array::c_style | py::array::forcecast> ok_;
  py::object status_ = py::none();
  bool has_regions_ = false;
};

}  // namespace cp_py
