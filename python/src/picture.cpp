// instance_svg: the library's picture of one instance (visualization/instance_svg.hpp), the one the
// CLI's draw writes, from the arrays a user already has (an estimate() result and its inputs).
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <cmath>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include <conformal_pose/camera/pinhole.hpp>
#include <conformal_pose/visualization/instance_svg.hpp>

#include "arrays.hpp"
#include "geometry_args.hpp"
#include "bindings.hpp"
#include "stored_regions.hpp"
#include "symmetry.hpp"
#include "typing.hpp"

namespace cp_py {

namespace {

/// Row `index` of a batched argument [B, ...], checked against B.
Array item_array(const py::handle& obj, const char* name, int ndim, py::ssize_t index, py::ssize_t B) {
  Array a = as_array(obj, name, ndim);
  if (B >= 0 && a.shape(0) != B)
    value_error(std::string(name) + ": expected " + std::to_string(B) + " items (the result's), got shape " + shape_string(a));
  if (index >= a.shape(0))
    value_error(std::string("index: ") + std::to_string(index) + " is out of range for " + name + " of shape " + shape_string(a));
  return a;
}

std::string instance_svg(const ArrayLike& camera_K, const ArrayLike& keypoints_3d_m, const std::pair<double, double>& image_size,
                         const py::object& result_h, py::ssize_t index, const OptionalArrayLike& means_h,
                         const py::object& regions_h, const OptionalArrayLike& keypoints_gt_h,
                         const OptionalArrayLike& R_gt_h, const OptionalArrayLike& t_gt_h,
                         const OptionalSymmetryGroup& symmetries, const std::string& background, const std::string& title,
                         const OptionalStr& caption_h, bool crop) {
  if (index < 0) value_error("index: must be >= 0, got " + std::to_string(index));
  const cp::PinholeCamera<double> camera = camera_arg(camera_K);
  Array P = as_array(keypoints_3d_m, "keypoints_3d_m", 2);
  check_shape(P, "keypoints_3d_m", {-1, 3}, "[N, 3]");
  check_finite(P, "keypoints_3d_m");
  const py::ssize_t N = P.shape(0);
  cp::InstanceDrawing d;
  for (py::ssize_t k = 0; k < N; ++k) d.keypoints_3d_m.emplace_back(P.at(k, 0), P.at(k, 1), P.at(k, 2));

  py::ssize_t B = -1;
  const cp::SymmetryGroup& group = symmetry_group_arg(symmetries);
  std::optional<StoredRegions> stored;
  std::string region;
  if (!result_h.is_none()) {
    if (!py::isinstance<py::dict>(result_h)) value_error("result: expected the dict estimate() returned, or None");
    const auto result = py::reinterpret_borrow<PoseResult>(result_h);
    stored.emplace(result, false);
    if (result.contains("region") && !result["region"].is_none()) region = py::str(result["region"]).cast<std::string>();
    B = stored->B;
    if (index >= B) value_error("index: " + std::to_string(index) + " is out of range for a result of " + std::to_string(B) + " items");
  }
  if (!means_h.is_none()) {
    Array m = item_array(means_h, "means", 3, index, B);
    check_shape(m, "means", {-1, N, 2}, "[B, N, 2]");
    check_finite(m, "means");
    for (py::ssize_t k = 0; k < N; ++k) d.means_px.emplace_back(m.at(index, k, 0), m.at(index, k, 1));
  }
  if (!regions_h.is_none()) {
    if (!py::isinstance<py::dict>(regions_h) || !regions_h.contains("center") || !regions_h.contains("shape"))
      value_error("regions: expected the dict keypoint_regions() returned (keys 'center' and 'shape')");
    Array c = item_array(regions_h["center"], "regions['center']", 3, index, B);
    check_shape(c, "regions['center']", {-1, N, 2}, "[B, N, 2]");
    Array s = item_array(regions_h["shape"], "regions['shape']", 4, index, B);
    check_shape(s, "regions['shape']", {c.shape(0), N, 2, 2}, "[B, N, 2, 2]");
    for (py::ssize_t k = 0; k < N; ++k) {
      const Eigen::Vector2d center(c.at(index, k, 0), c.at(index, k, 1));
      Eigen::Matrix2d S;
      S << s.at(index, k, 0, 0), s.at(index, k, 0, 1), s.at(index, k, 1, 0), s.at(index, k, 1, 1);
      try {
        d.regions.push_back(cp::all_finite(S) ? cp::KeypointRegion<double>::ellipse(center, S)
                                              : cp::KeypointRegion<double>::unbounded(center, cp::RegionShape::Ellipse));
      } catch (const cp::invalid_argument& e) {
        value_error("regions[" + std::to_string(index) + "][" + std::to_string(k) + "]: " + e.what());
      }
    }
  }
  if (!keypoints_gt_h.is_none()) {
    const EquivalentKeypoints g = equivalent_keypoints_arg(keypoints_gt_h, "keypoints_gt", B, N);
    if (index >= g.B) value_error("index: " + std::to_string(index) + " is out of range for keypoints_gt");
    d.keypoints_gt_px = g.set(index, 0);
  }
  if (R_gt_h.is_none() != t_gt_h.is_none()) value_error("R_gt, t_gt: give both or neither");
  if (!R_gt_h.is_none()) {
    Array R = item_array(R_gt_h, "R_gt", 3, index, B);
    check_shape(R, "R_gt", {-1, 3, 3}, "[B, 3, 3]");
    Array t = item_array(t_gt_h, "t_gt", 2, index, B);
    check_shape(t, "t_gt", {R.shape(0), 3}, "[B, 3]");
    check_finite(R, "R_gt");
    check_finite(t, "t_gt");
    const cp::Pose<double> gt{Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(R.data() + 9 * index),
                              Eigen::Vector3d(t.at(index, 0), t.at(index, 1), t.at(index, 2))};
    if (!cp::is_rotation(gt.R)) value_error("R_gt[" + std::to_string(index) + "]: not a rotation");
    d.pose_gt = gt;
  }
  const bool pose_ok = stored && stored->ok(index);
  if (pose_ok) {
    d.estimate = stored->estimate(index);
    if (stored->region_made(index)) {
      if (stored->rotation != cp::Tangent::name)
        value_error("result: its regions are in the '" + stored->rotation +
                    "' chart; the picture needs 'tangent' (PoseEstimator(..., rotation='tangent'))");
      d.region = stored->region<cp::Tangent>(index);
      // As the region was returned: all of R^3 holds every pose and has no boundary to draw.
      if (stored->unbounded(index)) d.region.status = cp::PoseRegionStatus::Unbounded;
    }
  }
  const std::string verdict = cp::coverage_verdict(pose_ok, d.region, d.pose_gt, group);
  cp::InstanceSvgOptions o;
  if (!(image_size.first > 0 && image_size.second > 0))
    value_error("image_size: (width, height) must be positive");
  o.width_px = image_size.first;
  o.height_px = image_size.second;
  o.background_href = background;
  o.title = title;
  o.caption = caption_h.is_none() ? (region.empty() ? verdict : region + ": " + verdict) : caption_h.cast<std::string>();
  o.crop = crop;
  return cp::instance_svg(camera, d, o).svg;
}

}  // namespace

void bind_picture(py::module_& m) {
  m.def("instance_svg", &instance_svg, py::arg("camera_K"), py::arg("keypoints_3d_m"), py::arg("image_size"),
        py::arg("result") = py::none(), py::arg("index") = 0, py::arg("means") = py::none(),
        py::arg("regions") = py::none(), py::arg("keypoints_gt") = py::none(), py::arg("R_gt") = py::none(),
        py::arg("t_gt") = py::none(), py::arg("symmetries") = py::none(), py::arg("background") = "",
        py::arg("title") = "", py::arg("caption") = py::none(), py::arg("crop") = false,
        "The SVG picture of item `index` (the CLI's draw): the keypoint regions (keypoint_regions' dict), predicted "
        "means and true keypoints, the axes at the estimate of `result` (PoseEstimator.estimate's, tangent chart) and "
        "at R_gt, t_gt, and poses on the region's boundary. Batched arguments are [B, ...] as given to estimate(). "
        "image_size (width, height) px; background a data: URI or a path to link, empty for a blank canvas; caption "
        "None: '<region>: ' and coverage_verdict's words (true pose inside, a symmetric equivalent of the true pose "
        "inside, true pose outside, no region, no pose).");
}

}  // namespace cp_py
