// Heatmaps to Gaussians, keypoint regions and membership, pose membership and the paper's metrics
// on arrays: each a call of the library's own function per item.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <algorithm>
#include <cmath>
#include <string>
#include <utility>
#include <vector>

#include <conformal_pose/calibration/keypoint_calibrator.hpp>
#include <conformal_pose/keypoints/heatmap.hpp>
#include <conformal_pose/metrics/metrics.hpp>
#include <conformal_pose/propagation/pose_region.hpp>

#include "arrays.hpp"
#include "geometry_args.hpp"
#include "bindings.hpp"
#include "options.hpp"
#include "stored_regions.hpp"
#include "symmetry.hpp"
#include "typing.hpp"

namespace cp_py {

namespace {

std::pair<py::array_t<double>, py::array_t<double>> gaussians_from_heatmaps(const ArrayLike& heatmaps, double stride, double offset, double pixel_variance) {
  Array h = as_array(heatmaps, "heatmaps", 4);
  check_finite(h, "heatmaps");
  const cp::HeatmapOptions options{stride, offset, pixel_variance};
  cp::check_heatmap_options(options);
  const py::ssize_t B = h.shape(0), N = h.shape(1), H = h.shape(2), W = h.shape(3);
  if (H < 1 || W < 1) value_error("heatmaps: empty maps, got shape " + shape_string(h));
  auto means = new_array({B, N, 2});
  auto covs = new_array({B, N, 2, 2});
  const double* src = h.data();
  double* m = means.mutable_data();
  double* c = covs.mutable_data();
  py::ssize_t bad = -1;
  {
    py::gil_scoped_release release;
    for (py::ssize_t k = 0; k < B * N && bad < 0; ++k) {
      const cp::HeatmapMoments g =
          cp::heatmap_moments(src + k * H * W, static_cast<std::size_t>(H), static_cast<std::size_t>(W), options);
      if (!g.ok) {
        bad = k;
        break;
      }
      m[2 * k] = g.mean(0);
      m[2 * k + 1] = g.mean(1);
      c[4 * k] = g.cov(0, 0);
      c[4 * k + 1] = g.cov(0, 1);
      c[4 * k + 2] = g.cov(1, 0);
      c[4 * k + 3] = g.cov(1, 1);
    }
  }
  if (bad >= 0)
    value_error("heatmaps[" + std::to_string(bad / N) + ", " + std::to_string(bad % N) + "]: no positive mass");
  return {means, covs};
}

/// Keypoint regions at quantile q under a score: centres [B,N,2], shapes [B,N,2,2] (inf when unbounded).
KeypointRegionsResult keypoint_regions(const ArrayLike& means, const ArrayLike& covs, double q, const std::string& score) {
  if (std::isnan(q) || !(q > 0.0)) value_error("quantile: must be positive (inf allowed)");
  PredictionArrays p = prediction_arrays(means, covs, -1, "");
  auto centers = new_array({p.B, p.N, 2});
  auto shapes = new_array({p.B, p.N, 2, 2});
  py::array_t<double> radius(std::vector<py::ssize_t>{p.B});
  with_score(score, [&](auto tag) {
    using Score = decltype(tag);
    double* oc = centers.mutable_data();
    double* os = shapes.mutable_data();
    cp::KeypointRegions<double> regs(static_cast<std::size_t>(p.N));
    for (py::ssize_t i = 0; i < p.B; ++i) {
      for (py::ssize_t k = 0; k < p.N; ++k) {
        const py::ssize_t o = i * p.N + k;
        regs[static_cast<std::size_t>(k)] = cp::score_region<Score>(p.gaussian(i, k), q);
        const auto& r = regs[static_cast<std::size_t>(k)];
        oc[2 * o] = r.center()(0);
        oc[2 * o + 1] = r.center()(1);
        for (int e = 0; e < 4; ++e) os[4 * o + e] = r.shape()(e / 2, e % 2);
      }
      radius.mutable_at(i) = cp::mean_region_radius_px(regs);
    }
    return 0;
  });
  return KeypointRegionsResult(py::dict(py::arg("center") = centers, py::arg("shape") = shapes, py::arg("mean_radius_px") = radius));
}

/// Per keypoint and per instance: is keypoints_gt inside the ellipse {x : (x-c)^T S^-1 (x-c) <= 1}?
/// With equivalents (keypoints_gt[B,G,N,2]) per equivalent, and `all` when some equivalent's are.
KeypointsInRegionsResult keypoints_in_regions(const ArrayLike& centers_h, const ArrayLike& shapes_h, const ArrayLike& gt_h) {
  Array c = as_array(centers_h, "centers", 3);
  check_shape(c, "centers", {-1, -1, 2}, "[B, N, 2]");
  Array s = as_array(shapes_h, "shapes", 4);
  check_shape(s, "shapes", {c.shape(0), c.shape(1), 2, 2}, "[B, N, 2, 2]");
  check_finite(c, "centers");
  check_finite(s, "shapes", true);
  const py::ssize_t B = c.shape(0), N = c.shape(1);
  const EquivalentKeypoints g = equivalent_keypoints_arg(gt_h, "keypoints_gt", B, N);
  std::vector<py::ssize_t> each_shape{B, N};
  if (g.grouped) each_shape = {B, g.G, N};
  py::array_t<bool> each(each_shape), all(std::vector<py::ssize_t>{B});
  bool* e = each.mutable_data();
  cp::KeypointRegions<double> regions(static_cast<std::size_t>(N));
  for (py::ssize_t i = 0; i < B; ++i) {
    for (py::ssize_t k = 0; k < N; ++k) {
      const py::ssize_t o = i * N + k;
      const double* S = s.data() + 4 * o;
      const Eigen::Vector2d center(c.data()[2 * o], c.data()[2 * o + 1]);
      auto& r = regions[static_cast<std::size_t>(k)];
      if (std::isfinite(S[0]) && std::isfinite(S[1]) && std::isfinite(S[2]) && std::isfinite(S[3])) {
        Eigen::Matrix2d M;
        M << S[0], S[1], S[2], S[3];
        try {
          r = cp::KeypointRegion<double>::ellipse(center, M);
        } catch (const std::exception& ex) {
          value_error("shapes[" + std::to_string(i) + "][" + std::to_string(k) + "]: " + ex.what());
        }
      } else {
        r = cp::KeypointRegion<double>::unbounded(center, cp::RegionShape::Ellipse);
      }
    }
    bool any = false;
    for (py::ssize_t q = 0; q < g.G; ++q) {
      bool a = g.visible(i, q);
      for (py::ssize_t k = 0; k < N; ++k) {
        const bool inside = g.visible(i, q) && regions[static_cast<std::size_t>(k)].contains(g.at(i, q, k));
        e[(i * g.G + q) * N + k] = inside;
        a = a && inside;
      }
      any = any || a;
    }
    all.mutable_at(i) = any;
  }
  return KeypointsInRegionsResult(py::dict(py::arg("each") = each, py::arg("all") = all));
}

/// Whether true poses lie in the regions of an estimate() result (chart from the result).
PoseContainsResult pose_region_contains(const PoseResult& result, const ArrayLike& R_gt, const ArrayLike& t_gt,
                                        const OptionalSymmetryGroup& symmetries) {
  const cp::SymmetryGroup& group = symmetry_group_arg(symmetries);
  const StoredRegions stored(result);
  const py::ssize_t B = stored.B;
  const std::vector<cp::Pose<double>> truths = poses_arg(R_gt, t_gt, "R_gt", "t_gt", B);
  // The library's membership tests on the stored regions (PoseRegion::contains; covers_equivalent
  // with a group: some equivalent inside).
  py::array_t<bool> in_r(std::vector<py::ssize_t>{B}), in_t(std::vector<py::ssize_t>{B}), in_p(std::vector<py::ssize_t>{B});
  with_rotation(stored.rotation, [&](auto param) {
    using Param = decltype(param);
    for (py::ssize_t i = 0; i < B; ++i) {
      bool a = false, b = false, c = false;
      if (stored.ok(i)) {
        const cp::EquivalentCoverage covered =
            cp::covers_equivalent(stored.region<Param>(i), truths[static_cast<std::size_t>(i)], group);
        a = covered.rotation;
        b = covered.translation;
        c = covered.pose;
      }
      in_r.mutable_at(i) = a;
      in_t.mutable_at(i) = b;
      in_p.mutable_at(i) = c;
    }
    return 0;
  });
  return PoseContainsResult(py::dict(py::arg("rotation") = in_r, py::arg("translation") = in_t, py::arg("pose") = in_p));
}

py::array_t<double> mean_reprojection_error_px(const ArrayLike& camera_K, const ArrayLike& pts_h, const ArrayLike& R_h,
                                               const ArrayLike& t_h, const ArrayLike& gt_h) {
  const cp::PinholeCamera<double> cam = camera_arg(camera_K);
  Array P = as_array(pts_h, "keypoints_3d_m", 2);
  check_shape(P, "keypoints_3d_m", {-1, 3}, "[N, 3]");
  check_finite(P, "keypoints_3d_m");
  Array R = as_array(R_h, "R", 3);
  check_shape(R, "R", {-1, 3, 3}, "[B, 3, 3]");
  const py::ssize_t B = R.shape(0), N = P.shape(0);
  Array t = as_array(t_h, "t", 2);
  check_shape(t, "t", {B, 3}, "[B, 3]");
  const EquivalentKeypoints g = equivalent_keypoints_arg(gt_h, "keypoints_2d_gt", B, N);
  std::vector<Eigen::Vector3d> pts(static_cast<std::size_t>(N));
  for (py::ssize_t n = 0; n < N; ++n) pts[static_cast<std::size_t>(n)] = Eigen::Vector3d(P.at(n, 0), P.at(n, 1), P.at(n, 2));
  py::array_t<double> out(std::vector<py::ssize_t>{B});
  for (py::ssize_t i = 0; i < B; ++i) {
    cp::Pose<double> pose;
    pose.R = Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(R.data() + 9 * i);
    pose.t = Eigen::Map<const Eigen::Vector3d>(t.data() + 3 * i);
    // A failed estimate (NaN pose) is not accurate: +inf, as a point behind the camera. With
    // equivalents, the error against the nearest one's keypoints.
    double e = kInf;
    if (cp::all_finite(pose.R) && cp::all_finite(pose.t))
      for (py::ssize_t q = 0; q < g.G; ++q)
        if (g.visible(i, q)) e = std::min(e, cp::mean_reprojection_error_px(cam, pose, pts, g.set(i, q)));
    out.mutable_at(i) = e;
  }
  return out;
}

MethodMetricsResult method_metrics(const ArrayLike& accurate, const ArrayLike& kpt_covered, const ArrayLike& mean_radius_px,
                                   const ArrayLike& rot_inside, const ArrayLike& rot_volume, const ArrayLike& trans_inside,
                                   const ArrayLike& trans_volume, const OptionalArrayLike& rot_inside_tangent,
                                   const OptionalArrayLike& microseconds, double tau_R, double tau_t) {
  // flags: events (bool arrays allowed, as accurate() and the membership tests return them)
  auto vec = [](const py::handle& h, const char* name, bool flags = false) {
    Array a = as_array(h, name, 1, flags);
    const double* p = a.data();
    for (py::ssize_t k = 0; k < a.size(); ++k)
      if (std::isnan(p[k])) value_error(std::string(name) + ": NaN at index [" + std::to_string(k) + "]");
    return a;
  };
  Array acc = vec(accurate, "accurate", true), kc = vec(kpt_covered, "kpt_covered", true),
        rad = vec(mean_radius_px, "mean_radius_px");
  Array ri = vec(rot_inside, "rot_inside", true), rv = vec(rot_volume, "rot_volume"),
        ti = vec(trans_inside, "trans_inside", true), tv = vec(trans_volume, "trans_volume");
  const py::ssize_t n = acc.size();
  const bool has_rit = !rot_inside_tangent.is_none(), has_us = !microseconds.is_none();
  Array rit = has_rit ? vec(rot_inside_tangent, "rot_inside_tangent", true) : Array(std::vector<py::ssize_t>{n});
  Array us = has_us ? vec(microseconds, "microseconds") : Array(std::vector<py::ssize_t>{n});
  for (const auto& [a, name] : std::vector<std::pair<const Array*, const char*>>{
           {&kc, "kpt_covered"}, {&rad, "mean_radius_px"}, {&ri, "rot_inside"}, {&rv, "rot_volume"},
           {&ti, "trans_inside"}, {&tv, "trans_volume"}})
    if (a->size() != n) value_error(std::string(name) + ": length " + std::to_string(a->size()) + ", 'accurate' has " + std::to_string(n));
  if (has_rit && rit.size() != n) value_error("rot_inside_tangent: length differs from 'accurate'");
  if (has_us && us.size() != n) value_error("microseconds: length differs from 'accurate'");
  cp::VolumeThresholds tau;
  tau.rotation_deg3 = tau_R;
  tau.translation_m3 = tau_t;
  cp::MethodMetrics mm(tau);
  for (py::ssize_t i = 0; i < n; ++i) {
    cp::InstanceRecord r;
    r.accurate = acc.at(i) != 0.0;
    r.kpt_covered = kc.at(i) != 0.0;
    r.mean_radius_px = rad.at(i);
    r.rot_inside = ri.at(i) != 0.0;
    r.rot_volume = rv.at(i);
    r.trans_inside = ti.at(i) != 0.0;
    r.trans_volume = tv.at(i);
    r.rot_inside_tangent = has_rit ? rit.at(i) != 0.0 : r.rot_inside;
    r.microseconds = has_us ? us.at(i) : 0.0;
    try {
      mm.add(r);
    } catch (const std::exception& e) {
      value_error("instance " + std::to_string(i) + ": " + e.what());
    }
  }
  const cp::MethodSummary s = mm.summary();
  py::dict d;
  d["acc"] = s.acc;
  d["eta_kpt"] = s.eta_kpt;
  d["mean_radius_px"] = s.mean_radius_px;
  d["eta_R"] = s.eta_R;
  d["eta_t"] = s.eta_t;
  d["eta_R_tangent"] = s.eta_R_tangent;
  d["V_R_1e3deg3"] = s.V_R_1e3deg3 ? py::object(py::float_(*s.V_R_1e3deg3)) : py::object(py::none());
  d["V_t_1e-3m3"] = s.V_t_1em3m3 ? py::object(py::float_(*s.V_t_1em3m3)) : py::object(py::none());
  d["out_R"] = s.out_R;
  d["out_t"] = s.out_t;
  d["instances"] = s.instances;
  d["us_per_instance"] = s.us_per_instance;
  return MethodMetricsResult(std::move(d));
}

}  // namespace

void bind_metrics(py::module_& m) {
  m.def("gaussians_from_heatmaps", &gaussians_from_heatmaps, py::arg("heatmaps"), py::arg("stride") = 1.0,
        py::arg("offset") = 0.0, py::arg("pixel_variance") = 1.0 / 12.0,
        "(means[B,N,2], covs[B,N,2,2]) from heatmaps[B,N,H,W]: moments of max(h, 0), pixel (u, v) at "
        "stride * (column, row) + offset, plus pixel_variance (the quantization, 1/12) on the diagonal.");
  m.def("keypoint_regions", &keypoint_regions, py::arg("means"), py::arg("covs"), py::arg("quantile"),
        py::arg("score") = "mahalanobis", "Calibrated keypoint regions: dict center[B,N,2], shape[B,N,2,2], mean_radius_px[B].");
  m.def("keypoints_in_regions", &keypoints_in_regions, py::arg("centers"), py::arg("shapes"), py::arg("keypoints_gt"),
        "Membership of true keypoints: dict each[B,N], all[B] (eta_kpt's event); keypoints_gt[B,G,N,2] of a "
        "symmetric object gives each[B,G,N], and all[B] when some equivalent's are all inside.");
  m.def("pose_region_contains", &pose_region_contains, py::arg("result"), py::arg("R_gt"), py::arg("t_gt"),
        py::arg("symmetries") = py::none(),
        "Membership of true poses in the regions of an estimate() result: dict rotation[B], translation[B], pose[B]; "
        "with symmetries, of some equivalent T_gt * S (per block, and one equivalent in both for pose).");
  m.def("mean_reprojection_error_px", &mean_reprojection_error_px, py::arg("camera_K"), py::arg("keypoints_3d_m"),
        py::arg("R"), py::arg("t"), py::arg("keypoints_2d_gt"),
        "Per instance, the Acc metric's error (inf for a failed pose); keypoints_2d_gt[B,G,N,2]: against the nearest "
        "equivalent's keypoints.");
  m.def("method_metrics", &method_metrics, py::arg("accurate"), py::arg("kpt_covered"), py::arg("mean_radius_px"),
        py::arg("rot_inside"), py::arg("rot_volume"), py::arg("trans_inside"), py::arg("trans_volume"),
        py::arg("rot_inside_tangent") = py::none(), py::arg("microseconds") = py::none(),
        py::arg("tau_R") = cp::kTauRotationDeg3, py::arg("tau_t") = cp::kTauTranslationM3,
        "The paper's metrics (sec. 4.2) over instances: the keys of results.json.");
  m.def("binomial_interval", [](std::size_t k, std::size_t n, double confidence) {
        const cp::BinomialInterval ci = cp::binomial_interval(k, n, confidence);
        return std::pair<double, double>(ci.lower, ci.upper);
      }, py::arg("successes"), py::arg("n"), py::arg("confidence") = 0.95, "Clopper-Pearson interval (lower, upper).");
}

}  // namespace cp_py
