// PoseEstimator: one object and camera, batches of predictions or balls, and the pose calibration.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <memory>
#include <optional>
#include <string>
#include <tuple>
#include <variant>
#include <vector>

#include <conformal_pose/camera/pinhole.hpp>
#include <conformal_pose/pipeline/batch.hpp>
#include <conformal_pose/pipeline/pose_calibration.hpp>
#include <conformal_pose/pipeline/pose_estimator.hpp>
#include <conformal_pose/pnp/initializers.hpp>

#include "arrays.hpp"
#include "geometry_args.hpp"
#include "batch_output.hpp"
#include "bindings.hpp"
#include "calibration.hpp"
#include "options.hpp"
#include "symmetry.hpp"
#include "typing.hpp"

namespace cp_py {

namespace {

template <class Loss>
using Estimator = cp::PinholePoseEstimator<Loss>;

/// One estimator of any built-in loss.
template <class Tuple>
struct EstimatorOfAnyLoss;
template <class... Loss>
struct EstimatorOfAnyLoss<std::tuple<Loss...>> {
  using type = std::variant<std::unique_ptr<Estimator<Loss>>...>;
};

class PyPoseEstimator {
 public:
  /// Calls f(estimator) with the prototype of the chosen loss (defined first: its return type is deduced).
  template <class F>
  auto with_estimator(F&& f) const {
    return std::visit([&](const auto& est) { return f(*est); }, estimator_);
  }

  PyPoseEstimator(const py::handle& camera_K, const py::handle& keypoints_3d_m, const std::string& loss,
                  const py::dict& loss_parameters, const std::string& rotation)
      : loss_(loss), rotation_(rotation) {
    const cp::PinholeCamera<double> cam = camera_arg(camera_K);
    K_ = cam.K();
    Array P = as_array(keypoints_3d_m, "keypoints_3d_m", 2);
    check_shape(P, "keypoints_3d_m", {-1, 3}, "[N, 3]");
    check_finite(P, "keypoints_3d_m");
    if (P.shape(0) < 4)
      value_error("keypoints_3d_m: " + std::to_string(P.shape(0)) + " points, at least 4 are needed (N >= 4)");
    for (py::ssize_t n = 0; n < P.shape(0); ++n) points_.emplace_back(P.at(n, 0), P.at(n, 1), P.at(n, 2));
    with_rotation(rotation_, [](auto) { return 0; });  // validates the name
    with_loss(loss_, loss_parameters, [&](auto l) {
      using Loss = decltype(l);
      estimator_ = std::make_unique<Estimator<Loss>>(cp::PinholeObjective<Loss>(cam, points_, l), cp::EpnpInitializer(cam, points_));
      if constexpr (Loss::parameter != nullptr) parameter_ = l.parameter_value();
      return 0;
    });
  }

  py::ssize_t size() const { return static_cast<py::ssize_t>(points_.size()); }

  PoseResult estimate(const ArrayLike& means, const ArrayLike& covs, const QuantileArg& quantile, const std::string& region,
                      const PoseCalibrationArg& pose_calibration, const OptionalStr& score_arg, unsigned threads,
                      bool pose_jacobian, const OptionalBool& tangent_jacobian) const {
    const bool jacobian = pose_jacobian_flag(pose_jacobian, tangent_jacobian);
    if (quantile.is_none()) value_error("quantile: required (a float or the result of calibrate_keypoints)");
    const KeypointQuantile kq = keypoint_quantile(quantile, score_arg);
    const std::string& score = kq.score;
    const double q = kq.q;
    const cp::PoseRegionOptions options = region_options(region, pose_calibration);
    PredictionArrays p = prediction_arrays(means, covs, size(), "keypoints_3d_m");
    return with_score(score, [&](auto tag) {
      using Score = decltype(tag);
      return run(p.B, jacobian, region, [&](const auto& est, auto param, const cp::PoseBatchOutput& out) {
        using Param = decltype(param);
        const cp::PredictionBatch in = p.view();
        py::gil_scoped_release release;
        cp::estimate_batch<Param, Score>(est, in, q, options, out, cp::BatchOptions{threads});
      });
    });
  }

  PoseResult estimate_balls(const ArrayLike& centers, const ArrayLike& radii, const std::string& region,
                            const PoseCalibrationArg& pose_calibration, unsigned threads, bool pose_jacobian,
                            const OptionalBool& tangent_jacobian) const {
    const bool jacobian = pose_jacobian_flag(pose_jacobian, tangent_jacobian);
    const cp::PoseRegionOptions options = region_options(region, pose_calibration);
    Array c = as_array(centers, "centers", 3);
    check_shape(c, "centers", {-1, size(), 2}, "[B, N, 2]");
    Array r = as_array(radii, "radii", 2);
    check_shape(r, "radii", {c.shape(0), size()}, "[B, N]");
    check_finite(c, "centers");
    check_finite(r, "radii");
    const double* rp = r.data();
    for (py::ssize_t k = 0; k < r.size(); ++k)
      if (!(rp[k] > 0.0))
        value_error("radii[" + std::to_string(k / size()) + "][" + std::to_string(k % size()) + "]: must be positive, got " +
                    std::to_string(rp[k]));
    const cp::BallBatch in{static_cast<std::size_t>(c.shape(0)), static_cast<std::size_t>(size()), c.data(), r.data()};
    return run(c.shape(0), jacobian, region, [&](const auto& est, auto param, const cp::PoseBatchOutput& out) {
      using Param = decltype(param);
      py::gil_scoped_release release;
      cp::estimate_batch<Param>(est, in, options, out, cp::BatchOptions{threads});
    });
  }

  PoseScaleCalibration calibrate_pose(const ArrayLike& means, const ArrayLike& covs, const ArrayLike& R_gt,
                                      const ArrayLike& t_gt, const QuantileArg& quantile, double epsilon,
                                      const OptionalStr& score_arg, const std::string& rule, unsigned threads,
                                      const OptionalSymmetryGroup& symmetries) const {
    const cp::SymmetryGroup& group = symmetry_group_arg(symmetries);
    check_epsilon_arg(epsilon);
    const cp::QuantileRule qr = rule_from(rule);
    if (quantile.is_none()) value_error("quantile: required (a float or the result of calibrate_keypoints)");
    // The same reading as estimate(): a ConformalQuantile brings its score, and a score= that
    // disagrees with it is refused. Pose scales need bounded keypoint regions, so inf is refused too.
    const KeypointQuantile kq = keypoint_quantile(quantile, score_arg);
    const std::string& score = kq.score;
    const double q = kq.q;
    if (!std::isfinite(q))
      value_error("quantile: must be finite for a pose calibration (an infinite quantile has no pose error "
                  "scale), got inf");
    PredictionArrays p = prediction_arrays(means, covs, size(), "keypoints_3d_m");
    if (p.B < 1) value_error("means: empty calibration set (M = 0)");
    Array R = as_array(R_gt, "R_gt", 3);
    check_shape(R, "R_gt", {p.B, 3, 3}, "[M, 3, 3]");
    Array t = as_array(t_gt, "t_gt", 2);
    check_shape(t, "t_gt", {p.B, 3}, "[M, 3]");
    check_finite(R, "R_gt");
    check_finite(t, "t_gt");
    PoseScaleCalibration out;
    with_score(score, [&](auto tag) {
      using Score = decltype(tag);
      return with_estimator([&](const auto& est) {
        return with_rotation(rotation_, [&](auto param) {
          using Param = decltype(param);
          const cp::PredictionBatch in = p.view();
          cp::PoseScaleCalibration cal;
          {
            py::gil_scoped_release release;
            const auto records = cp::pose_calibration_records_batch<Param, Score>(est, in, q, R.data(), t.data(),
                                                                                  cp::BatchOptions{threads}, group);
            cal = cp::calibrate_pose_scales(records, epsilon, qr);
          }
          out.fields = cp::pose_calibration_fields(cal);
          out.rotation = rotation_;
          out.score = score;
          return 0;
        });
      });
    });
    return out;
  }

  const std::string& rotation() const { return rotation_; }
  const std::string& loss() const { return loss_; }
  /// The loss's parameter (Huber's delta, Cauchy's scale), None for a loss without one.
  OptionalFloat loss_parameter() const { return parameter_ ? py::object(py::float_(*parameter_)) : py::object(py::none()); }
  py::array_t<double> camera_K() const {
    py::array_t<double> a({3, 3});
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) a.mutable_at(r, c) = K_(r, c);
    return a;
  }
  py::array_t<double> keypoints_3d_m() const {
    py::array_t<double> a({size(), py::ssize_t(3)});
    for (py::ssize_t n = 0; n < size(); ++n)
      for (int c = 0; c < 3; ++c) a.mutable_at(n, c) = points_[static_cast<std::size_t>(n)](c);
    return a;
  }

 private:
  cp::PoseRegionOptions region_options(const std::string& region, const py::object& pose_calibration) const {
    return region_options_from(region, pose_calibration, rotation_);
  }

  /// Allocates the outputs, calls solve(estimator, Param{}, out), and packs the dict.
  template <class Solve>
  PoseResult run(py::ssize_t B, bool pose_jacobian, const std::string& region, Solve&& solve) const {
    BatchArrays a(B, size(), BatchOutputs{true, pose_jacobian, region == "joint"});
    with_estimator([&](const auto& est) {
      return with_rotation(rotation_, [&](auto param) {
        solve(est, param, a.output());
        return 0;
      });
    });
    py::dict d = a.pack();
    d["rotation"] = rotation_;
    d["region"] = region;
    return PoseResult(std::move(d));
  }

  Eigen::Matrix3d K_;
  std::vector<Eigen::Vector3d> points_;
  std::string loss_;
  std::optional<double> parameter_;
  std::string rotation_;
  EstimatorOfAnyLoss<cp::BuiltinLosses>::type estimator_;
};

}  // namespace

void bind_estimator(py::module_& m) {
  py::class_<PyPoseEstimator>(m, "PoseEstimator",
                              "The pipeline for one object and camera: camera_K[3,3] (px), keypoints_3d_m[N,3] "
                              "(m, N >= 4). estimate() solves B images at once on `threads` threads.")
      .def(py::init([](const ArrayLike& K, const ArrayLike& P, const std::string& loss, const OptionalFloat& huber_delta,
                       const OptionalFloat& cauchy_scale, const std::string& rotation) {
             return std::make_unique<PyPoseEstimator>(K, P, loss, loss_parameters(huber_delta, cauchy_scale), rotation);
           }),
           py::arg("camera_K"), py::arg("keypoints_3d_m"), py::arg("loss") = "huber", py::arg("huber_delta") = py::none(),
           py::arg("cauchy_scale") = py::none(), py::arg("rotation") = "tangent",
           "An estimator for one object and camera; loss one of LOSSES, with its parameter (huber_delta, default "
           "1.345; cauchy_scale, default 2.0; whitened units) or None for the default.")
      .def("estimate", &PyPoseEstimator::estimate, py::arg("means"), py::arg("covs"), py::arg("quantile"),
           py::arg("region") = "unit", py::arg("pose_calibration") = py::none(), py::arg("score") = py::none(),
           py::arg("threads") = 0u, py::arg("pose_jacobian") = false, py::arg("tangent_jacobian") = py::none(),
           "Pose, IFT Jacobian and pose regions of B instances: means[B,N,2], covs[B,N,2,2]. The GIL is released. "
           "pose_jacobian adds J_pose_keypoints[B,6,2N] and H_yy[B,6,6] (tangent_jacobian: its deprecated name).")
      .def("estimate_balls", &PyPoseEstimator::estimate_balls, py::arg("centers"), py::arg("radii"),
           py::arg("region") = "unit", py::arg("pose_calibration") = py::none(), py::arg("threads") = 0u,
           py::arg("pose_jacobian") = false, py::arg("tangent_jacobian") = py::none(),
           "The same from calibrated balls: centers[B,N,2], radii[B,N].")
      .def("calibrate_pose", &PyPoseEstimator::calibrate_pose, py::arg("means"), py::arg("covs"), py::arg("R_gt"),
           py::arg("t_gt"), py::arg("quantile"), py::arg("epsilon"), py::arg("score") = py::none(),
           py::arg("rule") = "exact", py::arg("threads") = 0u, py::arg("symmetries") = py::none(),
           "The calibrated rules' scales from M instances with true poses R_gt[M,3,3], t_gt[M,3]; with symmetries, "
           "each score the min over the equivalents T_gt * S (pass the same group's keypoints to calibrate_keypoints).")
      .def_property_readonly("rotation", &PyPoseEstimator::rotation, "the rotation chart, one of ROTATIONS")
      .def_property_readonly("loss", &PyPoseEstimator::loss, "the loss, one of LOSSES")
      .def_property_readonly("loss_parameter", &PyPoseEstimator::loss_parameter, "the loss's parameter; None for quadratic")
      .def_property_readonly("huber_delta", [](const PyPoseEstimator& e) -> OptionalFloat {
        return e.loss() == cp::HuberLoss::name ? e.loss_parameter() : OptionalFloat(py::none());
      }, "Huber's delta when the loss is huber, else None")
      .def_property_readonly("camera_K", &PyPoseEstimator::camera_K, "[3,3], px")
      .def_property_readonly("keypoints_3d_m", &PyPoseEstimator::keypoints_3d_m, "[N,3], metres")
      .def("__len__", &PyPoseEstimator::size, "N, the object's keypoints");

}

}  // namespace cp_py
