// Camera and pose arguments of the bindings, read one way everywhere: camera_K[3,3] (or [B,3,3], one
// per item) through the library's own PinholeCamera checks, and poses R[B,3,3], t[B,3] checked to be
// finite rotations; every error is a ValueError naming the argument (and the item).
#pragma once

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <string>
#include <vector>

#include <Eigen/Core>

#include <conformal_pose/camera/pinhole.hpp>
#include <conformal_pose/core/pose.hpp>
#include <conformal_pose/rotation/so3.hpp>

#include "arrays.hpp"
#include "typing.hpp"

namespace cp_py {

/// A row-major 3x3 at p.
inline Eigen::Matrix3d matrix3(const double* p) { return Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(p); }

/// The camera of a row-major K at p, its checks reported under `what`.
inline cp::PinholeCamera<double> camera_at(const double* p, const std::string& what) {
  try {
    return cp::PinholeCamera<double>(matrix3(p));
  } catch (const cp::invalid_argument& e) {
    value_error(what + ": " + e.what());
  }
}

/// camera_K[3,3] (px).
inline cp::PinholeCamera<double> camera_arg(const py::handle& K_h, const char* name = "camera_K") {
  Array K = as_array(K_h, name, 2);
  check_shape(K, name, {3, 3}, "[3, 3]");
  check_finite(K, name);
  return camera_at(K.data(), name);
}

/// The camera of instance i: camera_K[3,3] for all, or camera_K[B,3,3] one each.
struct Cameras {
  std::vector<cp::PinholeCamera<double>> each;
  const cp::PinholeCamera<double>& operator[](py::ssize_t i) const { return each[each.size() == 1 ? 0 : static_cast<std::size_t>(i)]; }
};

inline Cameras cameras_arg(const ArrayLike& K_h, py::ssize_t B) {
  py::array raw = py::array::ensure(K_h);
  if (!(raw && raw.ndim() == 3)) return Cameras{{camera_arg(K_h)}};
  Array K = as_array(K_h, "camera_K", 3);
  check_shape(K, "camera_K", {B, 3, 3}, "[B, 3, 3]");
  check_finite(K, "camera_K");
  Cameras c;
  for (py::ssize_t i = 0; i < B; ++i) c.each.push_back(camera_at(K.data() + 9 * i, "camera_K[" + std::to_string(i) + "]"));
  return c;
}

/// B poses from R[B,3,3] and t[B,3] (checked: rotations, finite), named `R_name` / `t_name`; B = -1:
/// any count.
inline std::vector<cp::Pose<double>> poses_arg(const ArrayLike& R_h, const ArrayLike& t_h, const char* R_name,
                                               const char* t_name, py::ssize_t B = -1) {
  Array R = as_array(R_h, R_name, 3);
  check_shape(R, R_name, {B, 3, 3}, "[B, 3, 3]");
  Array t = as_array(t_h, t_name, 2);
  check_shape(t, t_name, {R.shape(0), 3}, "[B, 3]");
  check_finite(R, R_name);
  check_finite(t, t_name);
  std::vector<cp::Pose<double>> out(static_cast<std::size_t>(R.shape(0)));
  for (py::ssize_t i = 0; i < R.shape(0); ++i) {
    out[static_cast<std::size_t>(i)].R = matrix3(R.data() + 9 * i);
    if (!cp::is_rotation(out[static_cast<std::size_t>(i)].R))
      value_error(std::string(R_name) + "[" + std::to_string(i) + "]: not a rotation");
    out[static_cast<std::size_t>(i)].t = Eigen::Vector3d(t.data()[3 * i], t.data()[3 * i + 1], t.data()[3 * i + 2]);
  }
  return out;
}

}  // namespace cp_py
