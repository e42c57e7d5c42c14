// The numpy arrays a batch writes into (the library's PoseBatchOutput pointers) and the result dict
// of estimate(), estimate_balls() and pnp_batch(): one table of (key, shape, pointer), so that each
// array is allocated, handed to the C++ batch and returned under the same name.
#pragma once

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <cstddef>
#include <string>
#include <vector>

#include <conformal_pose/pipeline/batch.hpp>

#include "arrays.hpp"

namespace cp_py {

/// Which outputs a call asks for.
struct BatchOutputs {
  bool regions = true;           ///< the chart Jacobian, Sigma_y, the blocks, Euler angles, region_status
  bool pose_jacobian = false;    ///< J_pose_keypoints [B,6,2N] and H_yy [B,6,6]
  bool joint_region = false;     ///< the Joint rule's 6-D region
  bool hessian = false;          ///< H_yy [B,6,6] without J (pnp_batch: what its backward reads)
};

class BatchArrays {
 public:
  BatchArrays(py::ssize_t batch, py::ssize_t keypoints, const BatchOutputs& want)
      : batch_(batch), want_(want), near_(std::vector<py::ssize_t>{batch}), ok_(std::vector<py::ssize_t>{batch}),
        status_(static_cast<std::size_t>(batch)), region_status_(static_cast<std::size_t>(batch)),
        message_(static_cast<std::size_t>(batch)), near_flags_(static_cast<std::size_t>(batch)) {
    enum Group { Always, Regions, Jacobian, Hessian, Joint };
    struct Slot {
      const char* key;
      double* cp::PoseBatchOutput::*pointer;
      std::vector<py::ssize_t> tail;  ///< the shape after B
      Group group;
    };
    const py::ssize_t columns = 2 * keypoints;
    const Slot slots[] = {
        {"R", &cp::PoseBatchOutput::R, {3, 3}, Always},
        {"t_m", &cp::PoseBatchOutput::t, {3}, Always},
        {"gradient_norm", &cp::PoseBatchOutput::gradient_norm, {}, Always},
        {"euler_zyx_deg", &cp::PoseBatchOutput::euler_zyx_deg, {3}, Regions},
        {"jacobian", &cp::PoseBatchOutput::jacobian, {6, columns}, Regions},
        {"pose_covariance", &cp::PoseBatchOutput::pose_covariance, {6, 6}, Regions},
        {"rotation_center", &cp::PoseBatchOutput::rotation_center, {3}, Regions},
        {"rotation_shape", &cp::PoseBatchOutput::rotation_shape, {3, 3}, Regions},
        {"rotation_scale", &cp::PoseBatchOutput::rotation_scale, {}, Regions},
        {"rotation_volume_deg3", &cp::PoseBatchOutput::rotation_volume_deg3, {}, Regions},
        {"translation_center", &cp::PoseBatchOutput::translation_center, {3}, Regions},
        {"translation_shape", &cp::PoseBatchOutput::translation_shape, {3, 3}, Regions},
        {"translation_scale", &cp::PoseBatchOutput::translation_scale, {}, Regions},
        {"translation_volume_m3", &cp::PoseBatchOutput::translation_volume_m3, {}, Regions},
        {"joint_center", &cp::PoseBatchOutput::joint_center, {6}, Joint},
        {"joint_shape", &cp::PoseBatchOutput::joint_shape, {6, 6}, Joint},
        {"joint_scale", &cp::PoseBatchOutput::joint_scale, {}, Joint},
        {"joint_volume_deg3_m3", &cp::PoseBatchOutput::joint_volume_deg3_m3, {}, Joint},
        {"J_pose_keypoints", &cp::PoseBatchOutput::J_pose_keypoints, {6, columns}, Jacobian},
        {"H_yy", &cp::PoseBatchOutput::H_yy, {6, 6}, Hessian},
    };
    for (const Slot& s : slots) {
      const bool wanted = s.group == Always || (s.group == Regions && want_.regions) ||
                          (s.group == Jacobian && want_.pose_jacobian) ||
                          (s.group == Hessian && (want_.pose_jacobian || want_.hessian)) ||
                          (s.group == Joint && want_.joint_region);
      if (!wanted) continue;
      std::vector<py::ssize_t> shape{batch_};
      shape.insert(shape.end(), s.tail.begin(), s.tail.end());
      arrays_.push_back({s.key, new_array(shape)});
      output_.*(s.pointer) = arrays_.back().array.mutable_data();
    }
    output_.status = status_.data();
    output_.region_status = region_status_.data();
    output_.message = message_.data();
    output_.near_singularity = near_flags_.data();
  }

  /// What the C++ batch writes into.
  const cp::PoseBatchOutput& output() const { return output_; }

  /// The result dict: every array under its key, then status, ok, message (and region_status,
  /// near_singularity with the regions).
  py::dict pack() {
    py::list status, region_status, message;
    bool* ok = ok_.mutable_data();
    bool* near = near_.mutable_data();
    for (py::ssize_t i = 0; i < batch_; ++i) {
      const auto k = static_cast<std::size_t>(i);
      status.append(cp::to_string(status_[k]));
      region_status.append(cp::to_string(region_status_[k]));
      message.append(message_[k]);
      ok[i] = status_[k] == cp::PipelineStatus::Success;
      near[i] = near_flags_[k] != 0;
    }
    const py::module_ np = py::module_::import("numpy");
    py::dict d;
    for (const Named& a : arrays_) d[a.key] = a.array;
    // Deprecated key (one release, CHANGELOG.md): the same array under its old name.
    if (d.contains("J_pose_keypoints")) d["J_tangent"] = d["J_pose_keypoints"];
    if (want_.regions) {
      d["region_status"] = np.attr("array")(region_status, py::arg("dtype") = "U");
      d["near_singularity"] = near_;
    }
    d["status"] = np.attr("array")(status, py::arg("dtype") = "U");
    d["ok"] = ok_;
    d["message"] = message;
    return d;
  }

 private:
  struct Named {
    const char* key;
    py::array_t<double> array;
  };
  py::ssize_t batch_;
  BatchOutputs want_;
  std::vector<Named> arrays_;
  py::array_t<bool> near_, ok_;
  std::vector<cp::PipelineStatus> status_;
  std::vector<cp::PoseRegionStatus> region_status_;
  std::vector<std::string> message_;
  std::vector<unsigned char> near_flags_;
  cp::PoseBatchOutput output_;
};

}  // namespace cp_py
