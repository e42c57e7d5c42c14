/// @file
/// Symmetry groups of rigid objects (docs/design.md 10): the object-frame transforms S under which
/// the model looks the same, and the poses T_gt * S that a detector cannot tell apart from T_gt.
///
/// A transform S = (R_S, t_S) acts on object points, p -> R_S p + t_S, so the pose T * S maps p to
/// R (R_S p + t_S) + t: rotation R R_S, translation R t_S + t. The group holds the identity first,
/// then the discrete symmetries, then each continuous axis cut into K steps and composed with every
/// discrete one. BOP's models_info gives both kinds (in mm; the caller converts to m).
///
/// Continuous symmetries are approximated: a rotation about an axis is cut into
/// K = ceil(pi / max_step) steps of 2 pi / K, the BOP toolkit's rule, so that a point on the model's
/// bounding sphere (diameter d) moves at most max_step * d between neighbouring steps (default
/// 0.01, K = 315). "Some equivalent is covered" is then decided over the K steps only.
///
/// Why min over S keeps the conformal guarantee: the score of an instance becomes
/// a = min_S a(T_gt * S), a fixed function of the instance (its predictions, annotation and group),
/// applied alike to the calibration and the test instances. Exchangeable instances give
/// exchangeable scores, so the split-conformal quantile of these scores covers a new one with
/// probability >= 1 - eps: P(some symmetric equivalent of the truth is in the region) >= 1 - eps.
/// A group of size 1 gives exactly today's scores.
///
/// Read next: `calibration/keypoint_calibrator.hpp` (CalibrationInstance::keypoints_gt_equivalents)
/// and `calibration/pose_scale_calibration.hpp` (PoseCalibrationRecord::equivalent_errors).
#pragma once

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <limits>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "conformal_pose/core/common.hpp"
#include "conformal_pose/core/pose.hpp"
#include "conformal_pose/rotation/so3.hpp"

namespace conformal_pose {

/// A continuous rotational symmetry: every rotation about `axis` through the point `offset`.
struct ContinuousSymmetry {
  Eigen::Vector3d axis = Eigen::Vector3d::UnitZ();      ///< direction (object frame), nonzero; normalised on use
  Eigen::Vector3d offset_m = Eigen::Vector3d::Zero();  ///< a point on the axis, object frame, m
};

/// Options of SymmetryGroup's constructor.
struct SymmetryOptions {
  /// Largest move between neighbouring steps of a continuous symmetry, as a fraction of the model's
  /// diameter (the BOP toolkit's max_sym_disc_step): K = ceil(pi / max_step) steps. In (0, 1].
  double max_step = 0.01;
};

/// The object's symmetry transforms, identity first (see the file comment for the approximation).
class SymmetryGroup {
 public:
  /// The trivial group: the identity alone (an object without symmetries).
  SymmetryGroup() : transforms_(1) {}

  /// The group of the given symmetries.
  /// @param discrete the discrete symmetries S = (R_S, t_S [m]), the identity not included (it is
  ///   always the first element); each R_S a rotation and t_S finite.
  /// @param continuous the continuous symmetries, each cut into K steps (SymmetryOptions).
  /// @param options the step of the continuous symmetries.
  /// @throws conformal_pose::invalid_argument for a discrete R_S that is not a rotation, a non-finite
  ///   t_S, an axis that is zero or not finite, a non-finite offset, or max_step outside (0, 1].
  template <class U = void>
  SymmetryGroup(const std::vector<detail::Deferred<U, Pose<double>>>& discrete,
                const std::vector<detail::Deferred<U, ContinuousSymmetry>>& continuous,
                const SymmetryOptions& options = {}) {
    using P = detail::Deferred<U, Pose<double>>;  // deferred to the call (core/common.hpp)
    if (!(options.max_step > 0.0 && options.max_step <= 1.0))
      detail::throw_invalid("symmetry: max_step must lie in (0, 1]", options.max_step);
    std::vector<P> discrete_all(1);  // the identity, then the given ones
    for (std::size_t k = 0; k < discrete.size(); ++k) {
      const std::string which = "symmetry: discrete transform " + detail::to_string(k);
      if (!is_rotation(discrete[k].R)) detail::throw_invalid(which + ": the 3x3 part is not a rotation");
      if (!all_finite(discrete[k].t)) detail::throw_invalid(which + ": the translation is not finite");
      discrete_all.push_back(discrete[k]);
    }
    std::vector<P> steps(1);  // the identity, then every step of every continuous axis
    for (std::size_t a = 0; a < continuous.size(); ++a) {
      const detail::Deferred<U, ContinuousSymmetry>& c = continuous[a];
      const std::string which = "symmetry: continuous symmetry " + detail::to_string(a);
      const double norm = c.axis.norm();
      if (!all_finite(c.axis) || !(norm > 0.0) || !std::isfinite(norm))
        detail::throw_invalid(which + ": the axis is zero or not finite");
      if (!all_finite(c.offset_m)) detail::throw_invalid(which + ": the offset is not finite");
      const std::size_t K = continuous_steps(options.max_step);
      const Eigen::Vector3d u = c.axis / norm;
      for (std::size_t i = 1; i < K; ++i) {
        P s;
        s.R = so3_exp(Eigen::Vector3d(u * (2.0 * Constants<double>::pi() * double(i) / double(K))));
        s.t = c.offset_m - s.R * c.offset_m;  // rotation about the axis through offset_m
        steps.push_back(s);
      }
    }
    // C * D for every step C and discrete D, identity (C = D = I) first.
    transforms_.clear();
    transforms_.reserve(steps.size() * discrete_all.size());
    for (const P& C : steps)
      for (const P& D : discrete_all) transforms_.push_back(P{C.R * D.R, C.R * D.t + C.t});
  }

  /// Steps of one continuous symmetry: K = ceil(pi / max_step), the BOP toolkit's rule.
  /// @param max_step the largest move between steps, as a fraction of the model's diameter, in (0, 1].
  /// @return K (>= 4), the number of rotations about the axis, the identity included.
  static std::size_t continuous_steps(double max_step) {
    return static_cast<std::size_t>(std::ceil(Constants<double>::pi() / max_step));
  }

  /// The transforms, the identity first.
  /// @return size() object-frame transforms (R, t [m]).
  const std::vector<Pose<double>>& transforms() const { return transforms_; }
  /// Number of transforms, the identity included.
  /// @return 1 for an object without symmetries.
  std::size_t size() const { return transforms_.size(); }
  /// Whether the group is the identity alone.
  /// @return size() == 1: every symmetric function then gives today's result.
  bool trivial() const { return transforms_.size() == 1; }

  /// The poses a detector cannot tell apart from `pose`: pose * S for every S, pose itself first.
  /// @param pose a pose (p_cam = R p_obj + t, m).
  /// @return size() poses: rotation R R_S, translation R t_S + t.
  template <class U = void>
  std::vector<Pose<double>> equivalent_poses(const detail::Deferred<U, Pose<double>>& pose) const {
    using P = detail::Deferred<U, Pose<double>>;  // deferred to the call (core/common.hpp)
    std::vector<Pose<double>> out;
    out.reserve(transforms_.size());
    for (const P& s : transforms_) out.push_back(P{pose.R * s.R, pose.R * s.t + pose.t});
    return out;
  }

 private:
  std::vector<Pose<double>> transforms_;
};

/// Pose errors of a symmetric object: each the min over the equivalents pose_gt * S (for BOP-style
/// reports; the two minima may come from different S).
struct SymmetricPoseError {
  double rotation_deg = 0.0;  ///< min over S of the geodesic angle between R_hat and R_gt R_S, degrees
  double translation_m = 0.0;  ///< min over S of |t_hat - (R_gt t_S + t_gt)|, m
};

/// The rotation and translation errors of an estimate against the nearest equivalent of the truth.
/// @param estimate the estimated pose.
/// @param truth the annotated pose.
/// @param symmetries the object's symmetry group (trivial: the plain errors).
/// @return both minima.
template <class U = void>
SymmetricPoseError symmetric_pose_error(const detail::Deferred<U, Pose<double>>& estimate,
                                        const detail::Deferred<U, Pose<double>>& truth,
                                        const SymmetryGroup& symmetries) {
  SymmetricPoseError e{std::numeric_limits<double>::infinity(), std::numeric_limits<double>::infinity()};
  for (const detail::Deferred<U, Pose<double>>& p : symmetries.equivalent_poses(truth)) {
    e.rotation_deg = std::min(e.rotation_deg, rotation_angle(estimate.R, p.R) * 180.0 / Constants<double>::pi());
    e.translation_m = std::min(e.translation_m, (estimate.t - p.t).norm());
  }
  return e;
}

/// The keypoints a symmetric object shows under each other equivalent pose truth * S (S != the
/// identity), projected by `camera`: what CalibrationInstance::keypoints_gt_equivalents takes.
/// @tparam Camera a projection functor (camera/camera_contract.hpp).
/// @param camera the camera.
/// @param points_m the object's 3D keypoints, object frame, m.
/// @param truth the annotated pose.
/// @param symmetries the object's symmetry group.
/// @return one keypoint set (px, in the order of points_m) per transform after the identity, in
///   group order; an equivalent that puts a keypoint at depth <= 0 is left out (it cannot be seen).
template <class Camera>
std::vector<std::vector<Eigen::Vector2d>> equivalent_keypoints(const Camera& camera,
                                                               const std::vector<Eigen::Vector3d>& points_m,
                                                               const Pose<double>& truth,
                                                               const SymmetryGroup& symmetries) {
  std::vector<std::vector<Eigen::Vector2d>> out;
  const std::vector<Pose<double>> poses = symmetries.equivalent_poses(truth);
  out.reserve(poses.size() - 1);
  for (std::size_t k = 1; k < poses.size(); ++k) {
    std::vector<Eigen::Vector2d> x;
    x.reserve(points_m.size());
    bool visible = true;
    for (const Eigen::Vector3d& p : points_m) {
      const Eigen::Vector3d c = poses[k].transform(p);
      if (!(c.z() > 0.0)) {
        visible = false;
        break;
      }
      x.push_back(camera(c));
    }
    if (visible) out.push_back(std::move(x));
  }
  return out;
}

/// A BOP symmetry matrix (4x4, row-major in models_info; translation already in m) as a transform.
/// @param M the 4x4 matrix [R t; 0 0 0 1].
/// @param what the name to use in an error message, e.g. "models_info.json: obj 10: symmetries_discrete[0]".
/// @return the transform (R, t).
/// @throws conformal_pose::invalid_argument when the last row is not 0 0 0 1, the 3x3 part is not a
///   rotation (to 1e-6), or an entry is not finite.
template <class U = void>
Pose<double> symmetry_from_matrix(const detail::Deferred<U, Eigen::Matrix4d>& M, const std::string& what = "symmetry") {
  if (!all_finite(M)) detail::throw_invalid(what + ": an entry is not finite");
  if (!(M(3, 0) == 0.0 && M(3, 1) == 0.0 && M(3, 2) == 0.0 && M(3, 3) == 1.0))
    detail::throw_invalid(what + ": the last row must be 0 0 0 1");
  const detail::Deferred<U, Eigen::Matrix3d> R = M.template topLeftCorner<3, 3>();
  if (!is_rotation(R)) detail::throw_invalid(what + ": the 3x3 part is not a rotation");
  return Pose<double>{R, M.template topRightCorner<3, 1>()};
}

/// The compiled mode's instances of this header (core/common.hpp), defined in src/calibration.cpp.
/// `prefix` is `extern` or empty, as in CONFORMAL_POSE_IFT_INSTANCES (ift/ift.hpp).
#define CONFORMAL_POSE_SYMMETRY_INSTANCES(prefix)                                                            \
  prefix template SymmetricPoseError symmetric_pose_error<void>(const Pose<double>&, const Pose<double>&,     \
                                                            const SymmetryGroup&);                        \
  prefix template Pose<double> symmetry_from_matrix<void>(const Eigen::Matrix4d&, const std::string&);
#if CONFORMAL_POSE_EXTERN_INSTANCES
CONFORMAL_POSE_SYMMETRY_INSTANCES(extern)
#endif

}  // namespace conformal_pose
