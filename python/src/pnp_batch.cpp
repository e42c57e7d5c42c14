// pnp_batch: raw correspondences with per-item or shared geometry (the forward of conformal_pose.torch.pnp).
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <string>
#include <utility>
#include <vector>

#include <conformal_pose/pipeline/correspondence_batch.hpp>

#include "arrays.hpp"
#include "batch_output.hpp"
#include "bindings.hpp"
#include "options.hpp"
#include "typing.hpp"

namespace cp_py {

namespace {

/// An array of `ndim_shared` dimensions (shared by all items) or one more (per item, first
/// dimension B): which one, and the array.
std::pair<Array, bool> shared_or_per_item(const py::handle& obj, const char* name, int ndim_shared, py::ssize_t B,
                                          const std::vector<py::ssize_t>& tail, const char* dims_shared,
                                          const char* dims_item) {
  if (obj.is_none()) value_error(std::string(name) + ": expected an array, got None");
  py::array raw = py::array::ensure(obj);
  if (!raw) value_error(std::string(name) + ": expected a numeric array");
  const bool per_item = raw.ndim() == ndim_shared + 1;
  if (!per_item && raw.ndim() != ndim_shared)
    value_error(std::string(name) + ": expected shape " + dims_shared + " or " + dims_item + ", got " + shape_string(raw));
  Array a = as_array(obj, name, per_item ? ndim_shared + 1 : ndim_shared);
  std::vector<py::ssize_t> want;
  if (per_item) want.push_back(B);
  want.insert(want.end(), tail.begin(), tail.end());
  check_shape(a, name, want, per_item ? dims_item : dims_shared);
  check_finite(a, name);
  return {a, per_item};
}

PoseResult pnp_batch(const py::handle& x2d_h, const py::handle& x3d_h, const py::handle& K_h, const py::object& cov_h,
                   const py::object& weights_h, const std::string& loss, const py::dict& loss_parameters, const py::object& quantile,
                   const py::object& score_arg, const std::string& region, const py::object& pose_calibration,
                   const std::string& rotation, unsigned threads) {
  Array x2d = as_array(x2d_h, "x2d", 3);
  check_shape(x2d, "x2d", {-1, -1, 2}, "[B, N, 2]");
  check_finite(x2d, "x2d");
  const py::ssize_t B = x2d.shape(0), N = x2d.shape(1);
  if (N < 4) value_error("x2d: " + std::to_string(N) + " keypoints, at least 4 are needed (N >= 4)");
  const auto [x3d, x3d_item] = shared_or_per_item(x3d_h, "x3d", 2, B, {N, 3}, "[N, 3]", "[B, N, 3]");
  const auto [K, K_item] = shared_or_per_item(K_h, "K", 2, B, {3, 3}, "[3, 3]", "[B, 3, 3]");
  Array cov, weights;
  if (!cov_h.is_none()) {
    cov = as_array(cov_h, "cov", 4);
    check_shape(cov, "cov", {B, N, 2, 2}, "[B, N, 2, 2]");
    check_finite(cov, "cov");
  }
  if (!weights_h.is_none()) {
    weights = as_array(weights_h, "weights", 2);
    check_shape(weights, "weights", {B, N}, "[B, N]");
    check_finite(weights, "weights");
  }
  // Without a quantile: the pose and J only (unbounded keypoint regions, q = inf).
  const bool with_regions = !quantile.is_none();
  const KeypointQuantile kq = with_regions ? keypoint_quantile(quantile, score_arg) : KeypointQuantile{"mahalanobis", kInf};
  const std::string& score = kq.score;
  const double q = kq.q;
  if (!with_regions && (region != "unit" || !pose_calibration.is_none()))
    value_error("region: a pose region needs the keypoint quantile (quantile=...)");
  const cp::PoseRegionOptions options = region_options_from(region, pose_calibration, rotation);
  cp::CorrespondenceBatch in;
  in.batch = static_cast<std::size_t>(B);
  in.keypoints = static_cast<std::size_t>(N);
  in.x2d = x2d.data();
  in.x3d = x3d.data();
  in.x3d_per_item = x3d_item;
  in.K = K.data();
  in.K_per_item = K_item;
  in.covs = cov_h.is_none() ? nullptr : cov.data();
  in.weights = weights_h.is_none() ? nullptr : weights.data();
  BatchArrays a(B, N, BatchOutputs{with_regions, true, region == "joint"});
  const auto solve = [&](const auto& loss_fn) {
    with_rotation(rotation, [&](auto param) {
      using Param = decltype(param);
      return with_score(score, [&](auto tag) {
        using Score = decltype(tag);
        py::gil_scoped_release release;
        cp::estimate_correspondence_batch<Param, Score>(loss_fn, in, q, options, a.output(), cp::BatchOptions{threads});
        return 0;
      });
    });
  };
  with_loss(loss, loss_parameters, [&](const auto& l) {
    solve(l);
    return 0;
  });
  py::dict d = a.pack();
  d["rotation"] = rotation;
  d["region"] = with_regions ? py::object(py::str(region)) : py::object(py::none());
  return PoseResult(std::move(d));
}

}  // namespace

void bind_pnp_batch(py::module_& m) {
  m.def("pnp_batch", [](const ArrayLike& x2d, const ArrayLike& x3d, const ArrayLike& K, const OptionalArrayLike& cov,
                        const OptionalArrayLike& weights, const std::string& loss, const OptionalFloat& huber_delta,
                        const OptionalFloat& cauchy_scale, const OptionalQuantileArg& quantile, const OptionalStr& score,
                        const std::string& region, const PoseCalibrationArg& pose_calibration, const std::string& rotation,
                        unsigned threads) {
          return pnp_batch(x2d, x3d, K, cov, weights, loss, loss_parameters(huber_delta, cauchy_scale), quantile, score,
                           region, pose_calibration, rotation, threads);
        },
        py::arg("x2d"), py::arg("x3d"), py::arg("K"), py::arg("cov") = py::none(),
        py::arg("weights") = py::none(), py::arg("loss") = "huber", py::arg("huber_delta") = py::none(),
        py::arg("cauchy_scale") = py::none(),
        py::arg("quantile") = py::none(), py::arg("score") = py::none(), py::arg("region") = "unit",
        py::arg("pose_calibration") = py::none(), py::arg("rotation") = "tangent", py::arg("threads") = 0u,
        "PnP on raw correspondences with per-item or shared geometry: x2d[B,N,2], x3d[N,3]|[B,N,3], K[3,3]|[B,3,3], "
        "cov None|[B,N,2,2], weights None|[B,N] (W = weights * cov^-1). Always J_pose_keypoints[B,6,2N] (also "
        "under its deprecated key J_tangent) and H_yy[B,6,6]; the pose regions too when quantile is given. The GIL "
        "is released.");
}

}  // namespace cp_py
