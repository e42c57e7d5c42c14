/// @file
/// A picture of one instance as SVG: what a user looks at first. The CLI's `draw` and Python's
/// `conformal_pose.instance_svg` both call instance_svg(), so the two give the same picture.
///
/// On the camera image (an embedded or linked picture, or a blank canvas of the camera's size) it
/// draws:
///  - the keypoint regions as ellipses, the predicted means (dots) and the true keypoints (crosses);
///  - the object's axes (x red, y green, z blue) projected at the estimate (thick) and at the
///    annotated pose (dashed);
///  - the boundary of the pose region, as the axes projected at poses on it (thin). For the Joint
///    rule these are points on the 6-D ellipsoid's surface: its 12 principal extremes and more
///    directions of a fixed low-discrepancy set. For the block rules they are the rotation
///    ellipsoid's 6 principal extremes at t_hat and the translation ellipsoid's 6 at R_hat.
///
/// The region must be in the tangent chart (R = Exp(delta) R_hat), whose offsets map back to poses.
/// Numbers are written with 6 significant digits (printf's %.6g), so the same input gives the same
/// bytes on every platform that rounds the same. Strings only: no streams, no files.
///
/// Read next: `propagation/pose_region.hpp` (the region drawn) and `rotation/symmetry.hpp` (which
/// equivalent of the truth a caption may call covered).
#pragma once

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdio>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Eigenvalues>

#include "conformal_pose/core/common.hpp"
#include "conformal_pose/core/pose.hpp"
#include "conformal_pose/keypoints/keypoint_region.hpp"
#include "conformal_pose/propagation/pose_region.hpp"
#include "conformal_pose/rotation/parameterization.hpp"
#include "conformal_pose/rotation/so3.hpp"
#include "conformal_pose/rotation/symmetry.hpp"

namespace conformal_pose {

/// What is drawn of one instance (any part may be left empty).
struct InstanceDrawing {
  std::vector<Eigen::Vector3d> keypoints_3d_m = {};   ///< object frame, m: the axes are 0.6 x the farthest's distance
  std::vector<Eigen::Vector2d> means_px = {};         ///< predicted keypoint means (dots), px
  KeypointRegions<double> regions = {};               ///< keypoint regions (ellipses); unbounded ones are not drawn
  std::vector<Eigen::Vector2d> keypoints_gt_px = {};  ///< true keypoints (crosses), px
  std::optional<Pose<double>> pose_gt = {};           ///< annotated pose (dashed axes), if known
  std::optional<Pose<double>> estimate = {};          ///< the estimate (thick axes); empty when the solve failed
  PoseRegion<Tangent> region = {};                    ///< the pose region; its boundary is drawn when ok()
};

/// How the picture is framed and labelled.
struct InstanceSvgOptions {
  double width_px = 640.0;         ///< image width, px (the canvas and the view without crop)
  double height_px = 480.0;        ///< image height, px
  std::string background_href = {};  ///< the image as a data: URI or a path; empty: a blank canvas
  std::string title = {};          ///< first line of the header
  std::string caption = {};        ///< second line, e.g. "ours-joint, eps 0.1: true pose inside"
  bool crop = false;               ///< view the instance's bounding box (with a margin), drawn 640 px wide
  int joint_directions = 24;       ///< Joint rule: directions beyond the 12 principal extremes, >= 0
};

/// The picture and what it shows.
struct InstanceSvg {
  std::string svg = {};            ///< the SVG document
  std::size_t boundary_poses = 0;  ///< poses drawn on the region's boundary (0: none drawn)
};

/// `s` with XML's five special characters (& < > " ') escaped, for text and attribute values.
/// @param s any text.
/// @return the escaped text.
inline std::string xml_escape(const std::string& s) {
  std::string out;
  out.reserve(s.size());
  for (const char ch : s) {
    switch (ch) {
      case '&': out += "&amp;"; break;
      case '<': out += "&lt;"; break;
      case '>': out += "&gt;"; break;
      case '"': out += "&quot;"; break;
      case '\'': out += "&apos;"; break;
      default: out += ch;
    }
  }
  return out;
}

namespace detail {

/// A number as printf's %.6g writes it.
inline std::string svg_number(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.6g", v);
  return buf;
}

/// Unit directions in R^d: +-e_i, then `extra` more, each a Box-Muller normal per coordinate from two
/// additive recurrences (k sqrt(p) mod 1, p prime), normalised. Fixed, so that the same instance
/// always gives the same picture.
inline std::vector<Eigen::VectorXd> boundary_directions(int d, int extra) {
  static const double primes[] = {2, 3, 5, 7, 11, 13, 17, 19, 23, 29, 31, 37};
  std::vector<Eigen::VectorXd> out;
  for (int i = 0; i < d; ++i)
    for (const double s : {1.0, -1.0}) {
      Eigen::VectorXd e = Eigen::VectorXd::Zero(d);
      e(i) = s;
      out.push_back(e);
    }
  const double pi = Constants<double>::pi();
  for (int k = 1; k <= extra; ++k) {
    Eigen::VectorXd v(d);
    for (int i = 0; i < d; ++i) {
      const double a = std::fmod(k * std::sqrt(primes[(2 * i) % 12]), 1.0);
      const double b = std::fmod(k * std::sqrt(primes[(2 * i + 1) % 12]), 1.0);
      v(i) = std::sqrt(-2.0 * std::log(std::max(a, 1e-12))) * std::cos(2.0 * pi * b);
    }
    if (v.norm() > 0) out.push_back(v.normalized());
  }
  return out;
}

/// Points on the boundary of {d : d^T S^-1 d <= c} along unit directions, mapped by sqrt(c S).
inline std::vector<Eigen::VectorXd> ellipsoid_boundary(const Eigen::MatrixXd& S, double c,
                                                       const std::vector<Eigen::VectorXd>& dirs) {
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> es(S);
  const Eigen::MatrixXd root =
      es.eigenvectors() * (es.eigenvalues().cwiseMax(0.0) * c).cwiseSqrt().asDiagonal() * es.eigenvectors().transpose();
  std::vector<Eigen::VectorXd> out;
  out.reserve(dirs.size());
  for (const auto& u : dirs) out.push_back(root * u);
  return out;
}

/// The pose at tangent-chart offset (delta [deg], dt [m]) from `hat`.
inline Pose<double> tangent_offset_pose(const Pose<double>& hat, const Eigen::Vector3d& delta_deg, const Eigen::Vector3d& dt) {
  return Pose<double>{so3_exp(Eigen::Vector3d(delta_deg / Constants<double>::deg_per_rad())) * hat.R, hat.t + dt};
}

/// The bounding box of what is drawn (image px), for the cropped view.
struct SvgBox {
  double x0 = HUGE_VAL, y0 = HUGE_VAL, x1 = -HUGE_VAL, y1 = -HUGE_VAL;
  void add(const Eigen::Vector2d& p, double r) {
    if (!std::isfinite(p(0)) || !std::isfinite(p(1))) return;
    x0 = std::min(x0, p(0) - r);
    y0 = std::min(y0, p(1) - r);
    x1 = std::max(x1, p(0) + r);
    y1 = std::max(y1, p(1) + r);
  }
  bool valid() const { return x0 <= x1 && y0 <= y1; }
};

/// An element's attributes: name="value" pairs with numbers as svg_number writes them.
class SvgElement {
 public:
  explicit SvgElement(const char* tag) : text_(std::string("<") + tag) {}
  SvgElement& operator()(const char* name, double v) { return (*this)(name, svg_number(v)); }
  SvgElement& operator()(const char* name, const std::string& v) {
    text_ += std::string(" ") + name + "=\"" + v + "\"";
    return *this;
  }
  std::string close() const { return text_ + "/>\n"; }
  std::string close(const std::string& body, const char* tag) const { return text_ + ">" + body + "</" + tag + ">\n"; }

 private:
  std::string text_;
};

/// The axes' origin and three tips projected at `pose`; a point behind the camera is left out.
template <class Camera>
void append_axes(std::string& o, const Camera& camera, const Pose<double>& pose, double length, double width,
                 double opacity, const std::string& dash, SvgBox& box) {
  static const char* colours[] = {"#D62728", "#2CA02C", "#1F77B4"};
  const auto project = [&](const Eigen::Vector3d& p_obj, Eigen::Vector2d& uv) {
    const Eigen::Vector3d p = pose.transform(p_obj);
    if (!(p(2) > 0.0)) return false;
    uv = camera(p);
    return true;
  };
  Eigen::Vector2d origin, tip;
  if (!project(Eigen::Vector3d::Zero(), origin)) return;
  box.add(origin, width);
  for (int i = 0; i < 3; ++i) {
    if (!project(Eigen::Vector3d::Unit(i) * length, tip)) continue;
    box.add(tip, width);
    SvgElement line("line");
    line("x1", origin(0))("y1", origin(1))("x2", tip(0))("y2", tip(1))("stroke", std::string(colours[i]))(
        "stroke-width", width)("stroke-opacity", opacity)("stroke-linecap", std::string("round"));
    if (!dash.empty()) line("stroke-dasharray", dash);
    o += line.close();
  }
}

}  // namespace detail

/// The caption's verdict on an estimate's region, in the words both front ends print: "no pose",
/// "no region", "true pose inside", "a symmetric equivalent of the true pose inside" (the
/// annotated pose is outside, some other pose_gt * S inside), "true pose outside", or "region made"
/// when no truth is given.
/// @tparam Param the region's rotation chart.
/// @param pose_ok whether the estimate succeeded.
/// @param region its pose region (a NotRun one: "no region").
/// @param truth the annotated pose, if known.
/// @param symmetries the object's symmetry group (trivial: the truth alone).
/// @return the verdict.
template <class Param>
std::string coverage_verdict(bool pose_ok, const PoseRegion<Param>& region, const std::optional<Pose<double>>& truth,
                             const SymmetryGroup& symmetries = SymmetryGroup()) {
  if (!pose_ok) return "no pose";
  if (!region.formed()) return "no region";
  if (!truth) return "region made";
  if (region.contains(*truth)) return "true pose inside";
  return covers_equivalent(region, *truth, symmetries).pose ? "a symmetric equivalent of the true pose inside"
                                                             : "true pose outside";
}

/// The SVG picture of one instance (the file comment lists what is drawn).
/// @tparam Camera a projection functor (camera/camera_contract.hpp): p_cam [m] -> px.
/// @param camera the instance's camera.
/// @param d what to draw.
/// @param options the image size, background, labels and view.
/// @return the document and the number of poses drawn on the region's boundary.
/// @throws conformal_pose::invalid_argument for an image size that is not positive and finite, or
///   a negative joint_directions.
template <class Camera>
InstanceSvg instance_svg(const Camera& camera, const InstanceDrawing& d, const InstanceSvgOptions& options) {
  using detail::svg_number;
  const double W = options.width_px, H = options.height_px;
  if (!(W > 0.0 && std::isfinite(W) && H > 0.0 && std::isfinite(H)))
    detail::throw_invalid("instance_svg: the image size must be positive and finite, width", W);
  if (options.joint_directions < 0)
    detail::throw_invalid("instance_svg: joint_directions must be >= 0", options.joint_directions);
  InstanceSvg out;
  double extent = 0.0;
  for (const Eigen::Vector3d& p : d.keypoints_3d_m) extent = std::max(extent, p.norm());
  const double length = 0.6 * extent;
  detail::SvgBox box;
  std::string body;  // in image pixels
  if (options.background_href.empty())
    body += detail::SvgElement("rect")("x", 0.0)("y", 0.0)("width", W)("height", H)("fill", std::string("#F4F4F4")).close();
  else
    body += detail::SvgElement("image")("x", 0.0)("y", 0.0)("width", W)("height", H)(
                "xlink:href", xml_escape(options.background_href))("href", xml_escape(options.background_href))
                .close();

  // The pose region's boundary first, so that the estimate and the keypoints stay on top.
  const PoseRegion<Tangent>& region = d.region;
  if (d.estimate && region.ok()) {
    std::vector<Pose<double>> poses;
    // An infinite scale (a block holding every offset) has no boundary to draw.
    if (region.rule == RegionRule::Joint) {
      if (std::isfinite(region.joint.scale))
        for (const Eigen::VectorXd& v : detail::ellipsoid_boundary(region.joint.shape, region.joint.scale,
                                                                   detail::boundary_directions(6, options.joint_directions)))
          poses.push_back(detail::tangent_offset_pose(region.pose, v.head<3>(), v.tail<3>()));
    } else {
      if (std::isfinite(region.rotation.scale))
        for (const Eigen::VectorXd& v :
             detail::ellipsoid_boundary(region.rotation.shape, region.rotation.scale, detail::boundary_directions(3, 0)))
          poses.push_back(detail::tangent_offset_pose(region.pose, Eigen::Vector3d(v), Eigen::Vector3d::Zero()));
      if (std::isfinite(region.translation.scale))
        for (const Eigen::VectorXd& v : detail::ellipsoid_boundary(region.translation.shape, region.translation.scale,
                                                                   detail::boundary_directions(3, 0)))
          poses.push_back(detail::tangent_offset_pose(region.pose, Eigen::Vector3d::Zero(), Eigen::Vector3d(v)));
    }
    body += "<g id=\"pose-region-boundary\">\n";
    for (const Pose<double>& p : poses) detail::append_axes(body, camera, p, length, 1.2, 0.35, "", box);
    body += "</g>\n";
    out.boundary_poses = poses.size();
  }
  body += "<g id=\"keypoint-regions\">\n";
  for (const KeypointRegion<double>& r : d.regions) {
    if (!r.bounded()) continue;
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> es(r.shape());
    const Eigen::Vector2d major = es.eigenvectors().col(1);
    const double angle = std::atan2(major(1), major(0)) * Constants<double>::deg_per_rad();
    const double rx = std::sqrt(std::max(es.eigenvalues()(1), 0.0)), ry = std::sqrt(std::max(es.eigenvalues()(0), 0.0));
    box.add(r.center(), rx);
    body += detail::SvgElement("ellipse")("cx", r.center()(0))("cy", r.center()(1))("rx", rx)("ry", ry)(
                "transform", "rotate(" + svg_number(angle) + ' ' + svg_number(r.center()(0)) + ' ' +
                                 svg_number(r.center()(1)) + ")")("fill", std::string("#FF7F0E"))(
                "fill-opacity", 0.15)("stroke", std::string("#FF7F0E"))("stroke-width", 1.2)
                .close();
  }
  body += "</g>\n<g id=\"keypoints\">\n";
  for (const Eigen::Vector2d& m : d.means_px) box.add(m, 3.0);
  for (const Eigen::Vector2d& x : d.keypoints_gt_px) box.add(x, 4.0);
  for (const Eigen::Vector2d& m : d.means_px)
    body += detail::SvgElement("circle")("cx", m(0))("cy", m(1))("r", 2.5)("fill", std::string("#1F77B4")).close();
  for (const Eigen::Vector2d& x : d.keypoints_gt_px)
    body += detail::SvgElement("path")(
                "d", "M " + svg_number(x(0) - 4) + ' ' + svg_number(x(1) - 4) + " L " + svg_number(x(0) + 4) + ' ' +
                         svg_number(x(1) + 4) + " M " + svg_number(x(0) - 4) + ' ' + svg_number(x(1) + 4) + " L " +
                         svg_number(x(0) + 4) + ' ' + svg_number(x(1) - 4))("stroke", std::string("#2CA02C"))(
                "stroke-width", 1.5)
                .close();
  body += "</g>\n<g id=\"axes\">\n";
  if (d.pose_gt) detail::append_axes(body, camera, *d.pose_gt, length, 2.0, 0.9, "5,3", box);
  if (d.estimate) detail::append_axes(body, camera, *d.estimate, length, 3.0, 1.0, "", box);
  body += "</g>\n";

  // The view: the whole image, or the instance's box with a margin, inside the image.
  double vx = 0, vy = 0, vw = W, vh = H;
  if (options.crop && box.valid()) {
    const double margin = 0.15 * std::max(box.x1 - box.x0, box.y1 - box.y0) + 20.0;
    vx = std::max(0.0, box.x0 - margin);
    vy = std::max(0.0, box.y0 - margin);
    vw = std::min(W, box.x1 + margin) - vx;
    vh = std::min(H, box.y1 + margin) - vy;
    if (!(vw > 1.0 && vh > 1.0)) vx = 0, vy = 0, vw = W, vh = H;  // the instance is outside the image
  }
  const double out_w = options.crop ? 640.0 : W, out_h = out_w * vh / vw, f = vw / out_w;  // f: image px per output px
  std::string& doc = out.svg;
  doc = "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<svg xmlns=\"http://www.w3.org/2000/svg\" "
        "xmlns:xlink=\"http://www.w3.org/1999/xlink\" width=\"" +
        svg_number(out_w) + "\" height=\"" + svg_number(out_h) + "\" viewBox=\"" + svg_number(vx) + ' ' + svg_number(vy) +
        ' ' + svg_number(vw) + ' ' + svg_number(vh) + "\">\n" + body;
  doc += detail::SvgElement("rect")("x", vx)("y", vy)("width", vw)("height", 36 * f)("fill", std::string("white"))(
             "fill-opacity", 0.8)
             .close();
  const auto text = [&](double x, double y, double size, const std::string& t) {
    doc += detail::SvgElement("text")("x", vx + x * f)("y", vy + y * f)("font-size", size * f)(
               "font-family", std::string("sans-serif"))("fill", std::string("#222222"))
               .close(xml_escape(t), "text");
  };
  text(6, 14, 12, options.title);
  text(6, 30, 12, options.caption);
  text(6, out_h - 22, 10, "ellipses: keypoint regions; dots: predicted; crosses: true keypoints");
  text(6, out_h - 8, 10, "axes x y z (red green blue): thick at the estimate, dashed at the truth, thin on the region's boundary");
  doc += "</svg>\n";
  return out;
}

}  // namespace conformal_pose
