// Symmetric objects in the bindings: the `symmetries` argument (a conformal_pose.SymmetryGroup or
// None) and the true keypoints of every equivalent pose, keypoints_gt[B,G,N,2] (index-aligned with
// the group; NaN marks an equivalent that puts a keypoint behind the camera, which is skipped, as
// the C++ equivalent_keypoints leaves it out).
#pragma once

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <string>
#include <vector>

#include <Eigen/Core>

#include <conformal_pose/rotation/symmetry.hpp>

#include "arrays.hpp"
#include "typing.hpp"

namespace cp_py {

/// The group a `symmetries` argument stands for: None is the identity alone.
const cp::SymmetryGroup& symmetry_group_arg(const OptionalSymmetryGroup& symmetries);

/// True keypoints of B instances, [B,N,2] (G = 1) or [B,G,N,2] (one set per equivalent, the
/// annotated pose's first): the set g = 0 must be finite; a later set with a NaN is hidden.
struct EquivalentKeypoints {
  Array a;
  py::ssize_t B = 0, G = 1, N = 0;
  bool grouped = false;  ///< given as [B,G,N,2]
  bool visible(py::ssize_t i, py::ssize_t g) const { return visible_[static_cast<std::size_t>(i * G + g)]; }
  Eigen::Vector2d at(py::ssize_t i, py::ssize_t g, py::ssize_t k) const {
    const double* p = a.data() + 2 * ((i * G + g) * N + k);
    return Eigen::Vector2d(p[0], p[1]);
  }
  /// Set g of instance i as points (g must be visible).
  std::vector<Eigen::Vector2d> set(py::ssize_t i, py::ssize_t g) const {
    std::vector<Eigen::Vector2d> x(static_cast<std::size_t>(N));
    for (py::ssize_t k = 0; k < N; ++k) x[static_cast<std::size_t>(k)] = at(i, g, k);
    return x;
  }
  std::vector<bool> visible_;
};

/// Reads `name` as [B,N,2] or [B,G,N,2] (B, N checked when >= 0); ValueError naming the argument.
EquivalentKeypoints equivalent_keypoints_arg(const py::handle& obj, const char* name, py::ssize_t B, py::ssize_t N);

}  // namespace cp_py
