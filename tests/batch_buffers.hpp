// The caller memory of a batch call in the tests: the buffers a PoseBatchOutput points into, reset
// on every output() so that a test never reads what an earlier call wrote.
#pragma once

#include <cstddef>
#include <cstring>
#include <vector>

#include "conformal_pose/pipeline/batch.hpp"

namespace cp_test {

struct BatchBuffers {
  std::vector<double> R, t, J, rotation_scale, joint_shape;
  std::vector<conformal_pose::PipelineStatus> status;

  /// Every buffer sized for B items of N keypoints (numbers 0, statuses Error) and the output
  /// pointing into them.
  conformal_pose::PoseBatchOutput output(std::size_t B, std::size_t N) {
    using Out = conformal_pose::PoseBatchOutput;
    struct Slot {
      std::vector<double>* buffer;
      std::size_t per_item;
      double* Out::*pointer;
    };
    const Slot slots[] = {{&R, 9, &Out::R},
                          {&t, 3, &Out::t},
                          {&J, 12 * N, &Out::J_pose_keypoints},
                          {&rotation_scale, 1, &Out::rotation_scale},
                          {&joint_shape, 36, &Out::joint_shape}};
    Out o;
    for (const Slot& s : slots) {
      s.buffer->assign(s.per_item * B, 0.0);
      o.*(s.pointer) = s.buffer->data();
    }
    status.assign(B, conformal_pose::PipelineStatus::Error);
    o.status = status.data();
    return o;
  }

  /// The same bits in every buffer (NaN included: the outputs a rule does not fill are NaN).
  bool operator==(const BatchBuffers& o) const {
    const auto same = [](const std::vector<double>& a, const std::vector<double>& b) {
      return a.size() == b.size() && (a.empty() || std::memcmp(a.data(), b.data(), a.size() * sizeof(double)) == 0);
    };
    return same(R, o.R) && same(t, o.t) && same(J, o.J) && same(rotation_scale, o.rotation_scale) &&
           same(joint_shape, o.joint_shape) && status == o.status;
  }
};

}  // namespace cp_test
