// SymmetryGroup, the symmetric objects' pose errors, and the reading of keypoints_gt[B,G,N,2].
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>
#include <utility>
#include <vector>

#include <conformal_pose/camera/pinhole.hpp>
#include <conformal_pose/rotation/symmetry.hpp>

#include "arrays.hpp"
#include "geometry_args.hpp"
#include "bindings.hpp"
#include "symmetry.hpp"
#include "typing.hpp"

namespace cp_py {

const cp::SymmetryGroup& symmetry_group_arg(const OptionalSymmetryGroup& symmetries) {
  static const cp::SymmetryGroup trivial;
  if (symmetries.is_none()) return trivial;
  if (!py::isinstance<cp::SymmetryGroup>(symmetries))
    value_error("symmetries: expected a conformal_pose.SymmetryGroup or None, got " +
                std::string(py::str(py::type::of(symmetries).attr("__name__"))));
  return symmetries.cast<const cp::SymmetryGroup&>();
}

EquivalentKeypoints equivalent_keypoints_arg(const py::handle& obj, const char* name, py::ssize_t B, py::ssize_t N) {
  EquivalentKeypoints e;
  py::array raw = obj.is_none() ? py::array() : py::array::ensure(obj);
  const bool grouped = raw && raw.ndim() == 4;
  e.a = as_array(obj, name, grouped ? 4 : 3);
  if (grouped)
    check_shape(e.a, name, {B, -1, N, 2}, "[B, G, N, 2]");
  else
    check_shape(e.a, name, {B, N, 2}, "[B, N, 2]");
  e.grouped = grouped;
  e.B = e.a.shape(0);
  e.G = grouped ? e.a.shape(1) : 1;
  e.N = e.a.shape(grouped ? 2 : 1);
  if (e.G < 1) value_error(std::string(name) + ": no equivalents (G = 0); the annotated pose's keypoints come first");
  e.visible_.assign(static_cast<std::size_t>(e.B * e.G), true);
  const double* p = e.a.data();
  for (py::ssize_t i = 0; i < e.B; ++i)
    for (py::ssize_t g = 0; g < e.G; ++g)
      for (py::ssize_t k = 0; k < 2 * e.N; ++k) {
        const double v = p[(i * e.G + g) * 2 * e.N + k];
        if (std::isfinite(v)) continue;
        const std::string where = std::string(name) + "[" + std::to_string(i) + (grouped ? ", " + std::to_string(g) : "") +
                                  ", " + std::to_string(k / 2) + "]";
        if (g == 0) value_error(where + ": not finite (the annotated pose's keypoints must be)");
        if (!std::isnan(v)) value_error(where + ": infinite (NaN marks a hidden equivalent)");
        e.visible_[static_cast<std::size_t>(i * e.G + g)] = false;
      }
  return e;
}

namespace {

cp::SymmetryGroup make_group(const OptionalArrayLike& discrete_h, const OptionalArrayLike& continuous_h, double max_step) {
  std::vector<cp::Pose<double>> discrete;
  std::vector<cp::ContinuousSymmetry> continuous;
  if (!discrete_h.is_none() && py::len(discrete_h) > 0) {
    Array D = as_array(discrete_h, "discrete", 3);
    check_shape(D, "discrete", {-1, 4, 4}, "[D, 4, 4]");
    for (py::ssize_t k = 0; k < D.shape(0); ++k) {
      Eigen::Matrix4d M = Eigen::Map<const Eigen::Matrix<double, 4, 4, Eigen::RowMajor>>(D.data() + 16 * k);
      discrete.push_back(cp::symmetry_from_matrix(M, "discrete[" + std::to_string(k) + "]"));
    }
  }
  if (!continuous_h.is_none() && py::len(continuous_h) > 0) {
    Array C = as_array(continuous_h, "continuous", 3);
    check_shape(C, "continuous", {-1, 2, 3}, "[C, 2, 3] (axis, offset_m)");
    check_finite(C, "continuous");
    for (py::ssize_t k = 0; k < C.shape(0); ++k) {
      const double* c = C.data() + 6 * k;
      continuous.push_back({Eigen::Vector3d(c[0], c[1], c[2]), Eigen::Vector3d(c[3], c[4], c[5])});
    }
  }
  return cp::SymmetryGroup(discrete, continuous, cp::SymmetryOptions{max_step});
}

py::array_t<double> project_keypoints(const cp::SymmetryGroup& group, const ArrayLike& K_h, const ArrayLike& P_h,
                                      const ArrayLike& R_h, const ArrayLike& t_h) {
  const std::vector<cp::Pose<double>> truth = poses_arg(R_h, t_h, "R_gt", "t_gt");
  const py::ssize_t B = static_cast<py::ssize_t>(truth.size()), G = static_cast<py::ssize_t>(group.size());
  const Cameras cams = cameras_arg(K_h, B);
  Array P = as_array(P_h, "keypoints_3d_m", 2);
  check_shape(P, "keypoints_3d_m", {-1, 3}, "[N, 3]");
  check_finite(P, "keypoints_3d_m");
  const py::ssize_t N = P.shape(0);
  py::array_t<double> out(std::vector<py::ssize_t>{B, G, N, 2});
  double* o = out.mutable_data();
  for (py::ssize_t i = 0; i < B; ++i) {
    const std::vector<cp::Pose<double>> poses = group.equivalent_poses(truth[static_cast<std::size_t>(i)]);
    for (py::ssize_t g = 0; g < G; ++g) {
      double* x = o + 2 * N * (i * G + g);
      bool visible = true;
      for (py::ssize_t k = 0; k < N && visible; ++k) {
        const Eigen::Vector3d c = poses[static_cast<std::size_t>(g)].transform(Eigen::Vector3d(P.at(k, 0), P.at(k, 1), P.at(k, 2)));
        visible = cp::PinholeCamera<double>::in_front(c);
        if (!visible) break;
        const Eigen::Vector2d u = cams[i](c);
        x[2 * k] = u(0);
        x[2 * k + 1] = u(1);
      }
      if (!visible) std::fill(x, x + 2 * N, std::numeric_limits<double>::quiet_NaN());
    }
  }
  return out;
}

PoseErrorsResult pose_errors(const ArrayLike& R, const ArrayLike& t, const ArrayLike& R_gt, const ArrayLike& t_gt,
                     const OptionalSymmetryGroup& symmetries) {
  const std::vector<cp::Pose<double>> est = poses_arg(R, t, "R", "t");
  const std::vector<cp::Pose<double>> truth = poses_arg(R_gt, t_gt, "R_gt", "t_gt", static_cast<py::ssize_t>(est.size()));
  const cp::SymmetryGroup& group = symmetry_group_arg(symmetries);
  py::array_t<double> rot(std::vector<py::ssize_t>{static_cast<py::ssize_t>(est.size())});
  py::array_t<double> trans(std::vector<py::ssize_t>{static_cast<py::ssize_t>(est.size())});
  for (std::size_t i = 0; i < est.size(); ++i) {
    const cp::SymmetricPoseError e = cp::symmetric_pose_error(est[i], truth[i], group);
    rot.mutable_at(static_cast<py::ssize_t>(i)) = e.rotation_deg;
    trans.mutable_at(static_cast<py::ssize_t>(i)) = e.translation_m;
  }
  return PoseErrorsResult(py::dict(py::arg("rotation_deg") = rot, py::arg("translation_m") = trans));
}

}  // namespace

void bind_symmetry(py::module_& m) {
  py::class_<cp::SymmetryGroup>(
      m, "SymmetryGroup",
      "An object's symmetry transforms S (object frame), the identity first: the discrete ones, then each continuous "
      "axis cut into K = ceil(pi / max_step) steps (the BOP toolkit's rule) and composed with every discrete one. "
      "Pass it as `symmetries` to score, calibrate and cover the nearest equivalent pose T_gt * S.")
      .def(py::init(&make_group), py::arg("discrete") = py::none(), py::arg("continuous") = py::none(),
           py::arg("max_step") = 0.01,
           "discrete[D,4,4]: BOP's symmetries_discrete with the translation in m (the identity not included); "
           "continuous[C,2,3]: (axis, offset_m) per continuous symmetry; max_step in (0, 1]: the largest move "
           "between steps, as a share of the model's diameter. None or empty: the identity alone.")
      .def("__len__", &cp::SymmetryGroup::size, "G, the transforms with the identity")
      .def_property_readonly("trivial", &cp::SymmetryGroup::trivial, "whether the group is the identity alone")
      .def_property_readonly("transforms", [](const cp::SymmetryGroup& g) {
        const py::ssize_t G = static_cast<py::ssize_t>(g.size());
        py::array_t<double> out(std::vector<py::ssize_t>{G, 4, 4});
        for (py::ssize_t k = 0; k < G; ++k) {
          Eigen::Matrix4d M = Eigen::Matrix4d::Identity();
          M.topLeftCorner<3, 3>() = g.transforms()[static_cast<std::size_t>(k)].R;
          M.topRightCorner<3, 1>() = g.transforms()[static_cast<std::size_t>(k)].t;
          for (int e = 0; e < 16; ++e) out.mutable_at(k, e / 4, e % 4) = M(e / 4, e % 4);
        }
        return out;
      }, "[G,4,4] the transforms [R t; 0 0 0 1] (t in m), the identity first")
      .def("equivalent_poses", [](const cp::SymmetryGroup& g, const ArrayLike& R_h, const ArrayLike& t_h) {
        const std::vector<cp::Pose<double>> poses = poses_arg(R_h, t_h, "R", "t");
        const py::ssize_t B = static_cast<py::ssize_t>(poses.size()), G = static_cast<py::ssize_t>(g.size());
        py::array_t<double> R(std::vector<py::ssize_t>{B, G, 3, 3}), t(std::vector<py::ssize_t>{B, G, 3});
        for (py::ssize_t i = 0; i < B; ++i) {
          const std::vector<cp::Pose<double>> e = g.equivalent_poses(poses[static_cast<std::size_t>(i)]);
          for (py::ssize_t k = 0; k < G; ++k)
            for (int r = 0; r < 3; ++r) {
              t.mutable_at(i, k, r) = e[static_cast<std::size_t>(k)].t(r);
              for (int c = 0; c < 3; ++c) R.mutable_at(i, k, r, c) = e[static_cast<std::size_t>(k)].R(r, c);
            }
        }
        return std::make_pair(R, t);
      }, py::arg("R"), py::arg("t"),
           "The poses T * S of R[B,3,3], t[B,3] (m): (R[B,G,3,3], t[B,G,3]), T itself first.")
      .def("project_keypoints", &project_keypoints, py::arg("camera_K"), py::arg("keypoints_3d_m"), py::arg("R_gt"),
           py::arg("t_gt"),
           "The keypoints under every equivalent pose T_gt * S, keypoints_gt[B,G,N,2] px (the annotated pose's first), "
           "for calibrate_keypoints, keypoints_in_regions and mean_reprojection_error_px; an equivalent with a "
           "keypoint at depth <= 0 is NaN (hidden, skipped). camera_K[3,3] or [B,3,3].")
      .def("__repr__", [](const cp::SymmetryGroup& g) { return "SymmetryGroup(" + std::to_string(g.size()) + " transforms)"; });

  m.def("pose_errors", &pose_errors, py::arg("R"), py::arg("t"), py::arg("R_gt"), py::arg("t_gt"),
        py::arg("symmetries") = py::none(),
        "Rotation (geodesic, deg) and translation (m) errors of B estimates, each the min over the equivalents "
        "T_gt * S: dict rotation_deg[B], translation_m[B].");
}

}  // namespace cp_py
