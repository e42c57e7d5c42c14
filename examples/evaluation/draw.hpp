/// @file
/// A picture of one instance: what a user looks at first (the `draw` subcommand).
///
/// Not part of the library. It calibrates one method on its split, solves the chosen test instance,
/// builds its pose region in the tangent chart, decides whether the truth (with symmetry handling,
/// an equivalent) is inside, and hands all of it to the library's picture
/// (visualization/instance_svg.hpp), which Python's conformal_pose.instance_svg calls too.
#pragma once

#include <sstream>
#include <string>
#include <utility>

#include "conformal_pose/visualization/instance_svg.hpp"
#include "methods.hpp"

namespace cp_eval {
namespace draw {

namespace cp = conformal_pose;
namespace ev = conformal_pose::evaluation;

/// What the picture shows, for the caller's report.
struct InstancePicture {
  std::string svg;
  bool pose_ok = false;           ///< the estimate succeeded
  bool region_formed = false;     ///< a pose region was made
  std::string verdict;            ///< the caption's verdict (coverage_verdict): is the truth, or an equivalent, in it
  std::size_t boundary_poses = 0;  ///< poses drawn on the region's boundary
};

/// The picture of test instance `im` of `split` under method `m` (a deterministic method) with the
/// split's calibration `c`. `background_href` (a data: URI or a path) is the camera image, or empty
/// for a blank canvas. `crop`: the view is the instance's bounding box (with a margin) instead of
/// the whole image, drawn 640 px wide.
/// @throws conformal_pose::invalid_argument for a sampling method (they have no one pose region).
inline InstancePicture instance_svg(const ev::EvaluationSplit& split, const ev::EvaluationInstance& im,
                                    const SplitCalibration& c, Method m, const EvaluationOptions& o,
                                    const std::string& background_href, const std::string& title, bool crop = false) {
  if (m == Method::Ransag || m == Method::MonteCarlo)
    throw cp::invalid_argument(std::string("draw: ") + method_name(m) + " has no single pose region to draw");
  InstancePicture out;
  const cp::PinholeCamera<double>& camera = ev::camera_of(split, im);
  cp::RegionOptions paper_cap;
  paper_cap.radius_cap_px = cp_eval::impl::image_diagonal_px(split);
  const KeypointCalibration& k = c.keypoints(uses_symmetry(m, o.symmetry));
  const cp::KeypointRegions<double> regions =
      m == Method::PaperUnit
          ? cp_eval::impl::keypoint_regions<cp::PaperDetScore>(im.predictions, k.paper_det.quantile, paper_cap)
          : cp_eval::impl::keypoint_regions<cp::MahalanobisScore>(im.predictions, k.mahalanobis.quantile);
  auto est = cp_eval::impl::make_estimator(camera, im.keypoints_3d, o);
  const cp::PoseSolution& s = est.estimate(im.predictions);
  out.pose_ok = s.ok();
  cp::InstanceDrawing drawing;
  drawing.keypoints_3d_m = im.keypoints_3d;
  for (const auto& k : im.predictions) drawing.means_px.push_back(k.mean());
  drawing.regions = regions;
  drawing.keypoints_gt_px = im.keypoints_2d_gt;
  drawing.pose_gt = im.pose_gt;
  if (out.pose_ok) {
    drawing.estimate = s.pose();
    drawing.region = cp::make_pose_region<cp::Tangent>(s, regions, cp_eval::impl::region_options(m, c, false));
    out.region_formed = drawing.region.formed();
  }
  cp::InstanceSvgOptions view;
  view.width_px = split.image_size(0);
  view.height_px = split.image_size(1);
  view.background_href = background_href;
  view.title = title;
  std::ostringstream caption;
  out.verdict = cp::coverage_verdict(out.pose_ok, drawing.region, drawing.pose_gt, cp_eval::impl::symmetry_of(split, m, o));
  caption << method_name(m) << ", eps " << o.epsilon << ": " << out.verdict;
  view.caption = caption.str();
  view.crop = crop;
  cp::InstanceSvg picture = cp::instance_svg(camera, drawing, view);
  out.svg = std::move(picture.svg);
  out.boundary_poses = picture.boundary_poses;
  return out;
}

}  // namespace draw
}  // namespace cp_eval
