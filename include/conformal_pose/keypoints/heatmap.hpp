/// @file
/// A heatmap detector's output as the 2D Gaussian the pipeline takes: the moments of one heatmap.
///
/// The weight of pixel (column u, row v) is max(h, 0); its position in the image is
/// stride * (u, v) + offset (px). The mean is the weighted mean position; the covariance the
/// weighted covariance of the positions plus stride^2 * pixel_variance on the diagonal (the
/// quantization of a pixel: 1/12 for a uniform position inside it). Two passes, mean then centred
/// moments: one-pass moments cancel catastrophically for a peaked map.
///
/// Read next: `conformal_pose/keypoints/keypoint_gaussian.hpp` (the KeypointGaussian the moments
/// become) and `conformal_pose/scores/nonconformity_scores.hpp` (how that Gaussian is scored).
#pragma once

#include <algorithm>
#include <cmath>
#include <cstddef>

#include <Eigen/Core>

#include "conformal_pose/core/common.hpp"

namespace conformal_pose {

/// How heatmap pixels map to image pixels, and the quantization variance (in heatmap pixels^2).
struct HeatmapOptions {
  double stride = 1.0;                 ///< image pixels per heatmap pixel, > 0
  double offset = 0.0;                 ///< image position of heatmap pixel (0, 0), px
  double pixel_variance = 1.0 / 12.0;  ///< added to each diagonal entry before scaling, >= 0
};

/// The moments of one heatmap; ok is false when the map has no positive mass (mean and cov unset).
struct HeatmapMoments {
  bool ok = false;  ///< the map had positive mass; false: mean and cov are the zero defaults
  Eigen::Vector2d mean = Eigen::Vector2d::Zero();  ///< px
  Eigen::Matrix2d cov = Eigen::Matrix2d::Zero();   ///< px^2
};

/// Validates heatmap options.
/// @param o options: stride positive and finite, offset finite, pixel_variance >= 0 and finite.
/// @throws conformal_pose::invalid_argument naming the first option that fails.
inline void check_heatmap_options(const HeatmapOptions& o) {
  if (!(o.stride > 0.0) || !std::isfinite(o.stride)) detail::throw_invalid("stride: must be positive and finite", o.stride);
  if (!std::isfinite(o.offset)) detail::throw_invalid("offset: must be finite", o.offset);
  if (!(o.pixel_variance >= 0.0) || !std::isfinite(o.pixel_variance))
    detail::throw_invalid("pixel_variance: must be >= 0 and finite", o.pixel_variance);
}

/// The moments of the row-major map[height * width] (entry (v, u) at map[v * width + u]); the
/// entries must be finite (the caller checks: this loop is the hot one).
/// @param map pointer to height * width weights, row-major; negative entries count as 0.
/// @param height number of rows (v).
/// @param width number of columns (u).
/// @param o pixel-to-image mapping and quantization variance; not checked here (check_heatmap_options()).
/// @return mean (px) and covariance (px^2) in image coordinates; ok == false when the sum of
///   max(h, 0) is not positive (an empty, all-zero or all-negative map).
inline HeatmapMoments heatmap_moments(const double* map, std::size_t height, std::size_t width, const HeatmapOptions& o) {
  HeatmapMoments out;
  double s = 0.0, su = 0.0, sv = 0.0;
  for (std::size_t v = 0; v < height; ++v)
    for (std::size_t u = 0; u < width; ++u) {
      const double w = std::max(0.0, map[v * width + u]);
      s += w;
      su += w * static_cast<double>(u);
      sv += w * static_cast<double>(v);
    }
  if (!(s > 0.0)) return out;
  const double mu = su / s, mv = sv / s;
  double cuu = 0.0, cuv = 0.0, cvv = 0.0;
  for (std::size_t v = 0; v < height; ++v)
    for (std::size_t u = 0; u < width; ++u) {
      const double w = std::max(0.0, map[v * width + u]);
      const double du = static_cast<double>(u) - mu, dv = static_cast<double>(v) - mv;
      cuu += w * du * du;
      cuv += w * du * dv;
      cvv += w * dv * dv;
    }
  const double s2 = o.stride * o.stride;
  out.ok = true;
  out.mean = Eigen::Vector2d(o.stride * mu + o.offset, o.stride * mv + o.offset);
  out.cov(0, 0) = s2 * (cuu / s + o.pixel_variance);
  out.cov(0, 1) = out.cov(1, 0) = s2 * (cuv / s);
  out.cov(1, 1) = s2 * (cvv / s + o.pixel_variance);
  return out;
}

}  // namespace conformal_pose
