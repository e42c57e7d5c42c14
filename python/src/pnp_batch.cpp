// pnp_batch: raw correspondences with per-item or shared geometry (the forward of conformal_pose.torch.pnp).
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <algorithm>
#include <array>
#include <string>
#include <tuple>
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
                                          const char* dims_item, bool numpy_checks) {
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
  if (numpy_checks) check_finite(a, name);
  return {a, per_item};
}

/// The correspondences of pnp_batch and pnp_batch_backward, checked, and the library's view of them.
struct Correspondences {
  Array x2d, x3d, K, cov, weights;
  py::ssize_t B = 0, N = 0;
  cp::CorrespondenceBatch in;
};

/// `numpy_checks`: NaN and inf refused here with their numpy index ("x2d: NaN at index [0, 3, 1]");
/// without, the library's own checks of every number it reads name them ("x2d[0][3]: not finite").
Correspondences correspondences(const py::handle& x2d_h, const py::handle& x3d_h, const py::handle& K_h,
                                const py::object& cov_h, const py::object& weights_h, bool numpy_checks) {
  Correspondences c;
  c.x2d = as_array(x2d_h, "x2d", 3);
  check_shape(c.x2d, "x2d", {-1, -1, 2}, "[B, N, 2]");
  if (numpy_checks) check_finite(c.x2d, "x2d");
  const py::ssize_t B = c.x2d.shape(0), N = c.x2d.shape(1);
  c.B = B;
  c.N = N;
  if (N < 4) value_error("x2d: " + std::to_string(N) + " keypoints, at least 4 are needed (N >= 4)");
  bool x3d_item = false, K_item = false;
  std::tie(c.x3d, x3d_item) = shared_or_per_item(x3d_h, "x3d", 2, B, {N, 3}, "[N, 3]", "[B, N, 3]", numpy_checks);
  std::tie(c.K, K_item) = shared_or_per_item(K_h, "K", 2, B, {3, 3}, "[3, 3]", "[B, 3, 3]", numpy_checks);
  if (!cov_h.is_none()) {
    c.cov = as_array(cov_h, "cov", 4);
    check_shape(c.cov, "cov", {B, N, 2, 2}, "[B, N, 2, 2]");
    if (numpy_checks) check_finite(c.cov, "cov");
  }
  if (!weights_h.is_none()) {
    c.weights = as_array(weights_h, "weights", 2);
    check_shape(c.weights, "weights", {B, N}, "[B, N]");
    if (numpy_checks) check_finite(c.weights, "weights");
  }
  c.in.batch = static_cast<std::size_t>(B);
  c.in.keypoints = static_cast<std::size_t>(N);
  c.in.x2d = c.x2d.data();
  c.in.x3d = c.x3d.data();
  c.in.x3d_per_item = x3d_item;
  c.in.K = c.K.data();
  c.in.K_per_item = K_item;
  c.in.covs = cov_h.is_none() ? nullptr : c.cov.data();
  c.in.weights = weights_h.is_none() ? nullptr : c.weights.data();
  return c;
}

PoseResult pnp_batch(const Correspondences& c, const std::string& loss, const py::dict& loss_parameters,
                     const py::object& quantile, const py::object& score_arg, const std::string& region,
                     const py::object& pose_calibration, const std::string& rotation, unsigned threads, bool pose_jacobian) {
  // Without a quantile: the pose (and J if asked) only (unbounded keypoint regions, q = inf).
  const bool with_regions = !quantile.is_none();
  const KeypointQuantile kq = with_regions ? keypoint_quantile(quantile, score_arg) : KeypointQuantile{"mahalanobis", kInf};
  const std::string& score = kq.score;
  const double q = kq.q;
  if (!with_regions && (region != "unit" || !pose_calibration.is_none()))
    value_error("region: a pose region needs the keypoint quantile (quantile=...)");
  const cp::PoseRegionOptions options = region_options_from(region, pose_calibration, rotation);
  // J is formed only into the arrays that ask for it (the batch writes -H_inv H_yx there): the
  // IFT itself keeps H_yx and H_inv.
  cp::EstimatorOptions estimator_options;
  estimator_options.ift.jacobian = false;
  BatchArrays a(c.B, c.N, BatchOutputs{with_regions, pose_jacobian, region == "joint", true});
  const auto solve = [&](const auto& loss_fn) {
    with_rotation(rotation, [&](auto param) {
      using Param = decltype(param);
      return with_score(score, [&](auto tag) {
        using Score = decltype(tag);
        py::gil_scoped_release release;
        cp::estimate_correspondence_batch<Param, Score>(loss_fn, c.in, q, options, a.output(), cp::BatchOptions{threads},
                                                        estimator_options);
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

/// `obj` as a float64 array of shape `want` (dims named by `dims`). Not checked for NaN: the
/// forward's results hold NaN for its failed items, which the backward does not read (ok False);
/// the library checks the items it reads and names them.
Array shaped_array(const py::handle& obj, const char* name, const std::vector<py::ssize_t>& want, const char* dims) {
  Array a = as_array(obj, name, static_cast<int>(want.size()));
  check_shape(a, name, want, dims);
  return a;
}

PnpGradients pnp_batch_backward(const Correspondences& c, const py::handle& R_h, const py::handle& t_h,
                                const py::handle& H_h, const py::handle& grad_h, const py::object& ok_h,
                                const std::string& loss, const py::dict& loss_parameters, const py::object& wrt_h,
                                unsigned threads) {
  const py::ssize_t B = c.B, N = c.N;
  const Array R = shaped_array(R_h, "R", {B, 3, 3}, "[B, 3, 3]");
  const Array t = shaped_array(t_h, "t", {B, 3}, "[B, 3]");
  const Array H = shaped_array(H_h, "H_yy", {B, 6, 6}, "[B, 6, 6]");
  const Array g = shaped_array(grad_h, "grad_pose", {B, 6}, "[B, 6]");
  std::vector<unsigned char> ok;
  if (!ok_h.is_none()) {
    py::array raw = py::array::ensure(ok_h);
    if (!raw || raw.dtype().kind() != 'b' || raw.ndim() != 1 || raw.shape(0) != B)
      value_error("ok: expected a bool array of shape [B] = [" + std::to_string(B) + "], got " +
                  (raw ? shape_string(raw) + " of dtype " + std::string(py::str(raw.dtype())) : std::string("no array")));
    const auto flags = py::array_t<bool, py::array::c_style | py::array::forcecast>::ensure(raw);
    ok.assign(flags.data(), flags.data() + B);
  }
  std::vector<std::string> wrt;
  if (wrt_h.is_none()) {
    wrt.push_back("x2d");
    if (c.in.covs) wrt.push_back("cov");
    if (c.in.weights) wrt.push_back("weights");
  } else {
    if (py::isinstance<py::str>(wrt_h)) value_error("wrt: expected a sequence of names such as [\"x2d\"], got a str");
    for (const py::handle& h : wrt_h) {
      if (!py::isinstance<py::str>(h)) value_error("wrt: expected names (str), got " + std::string(py::str(py::type::of(h))));
      wrt.push_back(py::cast<std::string>(h));
    }
  }
  py::dict d;
  cp::CorrespondenceBatchGradients out;
  // The names wrt accepts, once: the switch below and the error text both read this list.
  static constexpr std::array<const char*, 5> kWrtNames{"x2d", "cov", "weights", "x3d", "K"};
  for (const std::string& name : wrt) {
    if (d.contains(name.c_str())) value_error("wrt: '" + name + "' is named twice");
    const auto it = std::find(kWrtNames.begin(), kWrtNames.end(), name);
    if (it == kWrtNames.end()) {
      std::string known;
      for (const char* n : kWrtNames) known += (known.empty() ? "" : ", ") + std::string(n);
      value_error("wrt: '" + name + "' is not one of " + known);
    }
    py::array_t<double> a;
    switch (it - kWrtNames.begin()) {
      case 0:
        a = new_array({B, N, 2});
        out.x2d = a.mutable_data();
        break;
      case 1:
        if (!c.in.covs) value_error("wrt: 'cov' needs cov (no covariance was given)");
        a = new_array({B, N, 2, 2});
        out.covs = a.mutable_data();
        break;
      case 2:
        if (!c.in.weights) value_error("wrt: 'weights' needs weights (no weights were given)");
        a = new_array({B, N});
        out.weights = a.mutable_data();
        break;
      case 3:
        a = c.in.x3d_per_item ? new_array({B, N, 3}) : new_array({N, 3});
        out.x3d = a.mutable_data();
        break;
      default:
        a = c.in.K_per_item ? new_array({B, 3, 3}) : new_array({3, 3});
        out.K = a.mutable_data();
        break;
    }
    d[name.c_str()] = a;
  }
  cp::CorrespondenceBatchUpstream up;
  up.R = R.data();
  up.t = t.data();
  up.H_yy = H.data();
  up.grad_pose = g.data();
  up.ok = ok_h.is_none() ? nullptr : ok.data();
  with_loss(loss, loss_parameters, [&](const auto& l) {
    py::gil_scoped_release release;
    cp::correspondence_batch_backward(l, c.in, up, out, cp::BatchOptions{threads});
    return 0;
  });
  return PnpGradients(std::move(d));
}

}  // namespace

void bind_pnp_batch(py::module_& m) {
  m.def("pnp_batch", [](const ArrayLike& x2d, const ArrayLike& x3d, const ArrayLike& K, const OptionalArrayLike& cov,
                        const OptionalArrayLike& weights, const std::string& loss, const OptionalFloat& huber_delta,
                        const OptionalFloat& cauchy_scale, const OptionalQuantileArg& quantile, const OptionalStr& score,
                        const std::string& region, const PoseCalibrationArg& pose_calibration, const std::string& rotation,
                        unsigned threads, bool pose_jacobian) {
          return pnp_batch(correspondences(x2d, x3d, K, cov, weights, true), loss, loss_parameters(huber_delta, cauchy_scale),
                           quantile, score, region, pose_calibration, rotation, threads, pose_jacobian);
        },
        py::arg("x2d"), py::arg("x3d"), py::arg("K"), py::arg("cov") = py::none(),
        py::arg("weights") = py::none(), py::arg("loss") = "huber", py::arg("huber_delta") = py::none(),
        py::arg("cauchy_scale") = py::none(),
        py::arg("quantile") = py::none(), py::arg("score") = py::none(), py::arg("region") = "unit",
        py::arg("pose_calibration") = py::none(), py::arg("rotation") = "tangent", py::arg("threads") = 0u,
        py::arg("pose_jacobian") = false,
        "PnP on raw correspondences with per-item or shared geometry: x2d[B,N,2], x3d[N,3]|[B,N,3], K[3,3]|[B,3,3], "
        "cov None|[B,N,2,2], weights None|[B,N] (W = weights * cov^-1). Always H_yy[B,6,6]; J_pose_keypoints[B,6,2N] "
        "(also under its deprecated key J_tangent) with pose_jacobian=True; the pose regions too when quantile is "
        "given. The GIL is released.");
  m.def("pnp_batch_backward",
        [](const ArrayLike& x2d, const ArrayLike& x3d, const ArrayLike& K, const ArrayLike& R, const ArrayLike& t,
           const ArrayLike& H_yy, const ArrayLike& grad_pose, const OptionalArrayLike& cov, const OptionalArrayLike& weights,
           const OptionalArrayLike& ok, const std::string& loss, const OptionalFloat& huber_delta,
           const OptionalFloat& cauchy_scale, const OptionalStrList& wrt, unsigned threads) {
          return pnp_batch_backward(correspondences(x2d, x3d, K, cov, weights, false), R, t, H_yy, grad_pose, ok, loss,
                                    loss_parameters(huber_delta, cauchy_scale), wrt, threads);
        },
        py::arg("x2d"), py::arg("x3d"), py::arg("K"), py::arg("R"), py::arg("t"), py::arg("H_yy"), py::arg("grad_pose"),
        py::arg("cov") = py::none(), py::arg("weights") = py::none(), py::arg("ok") = py::none(),
        py::arg("loss") = "huber", py::arg("huber_delta") = py::none(), py::arg("cauchy_scale") = py::none(),
        py::arg("wrt") = py::none(), py::arg("threads") = 0u,
        "The backward of pnp_batch by the IFT at its poses, without J: from grad_pose[B,6] = dL/d(delta, t) "
        "(tangent chart R = Exp(delta) R, per rad then per m) and pnp_batch's R, t_m and H_yy, the gradients "
        "dL/dx2d[B,N,2], dL/dcov[B,N,2,2] (symmetric), dL/dweights[B,N], dL/dx3d and dL/dK (shaped as x3d and K; "
        "a shared one gets the sum over the items; K's in its five intrinsics, the constant entries 0), one O(N) "
        "pass per item. wrt names which (default: x2d and those of cov and weights that are given); ok[B] (bool) "
        "False gives an item zero "
        "gradients and nothing of it is read (a failed item). Same inputs and loss as the forward. The GIL is released.");
}

}  // namespace cp_py
