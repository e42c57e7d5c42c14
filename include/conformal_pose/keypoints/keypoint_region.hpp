/// @file
/// A calibrated keypoint region: the ellipse {x : (x - c)^T S^-1 (x - c) <= 1} (a ball when S = r^2 I),
/// or the whole plane when the conformal quantile is infinite.
#pragma once

#include <cmath>
#include <limits>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Eigenvalues>

#include "conformal_pose/keypoints/keypoint_gaussian.hpp"

namespace conformal_pose {

enum class RegionShape { Ball, Ellipse };

template <class Scalar_>
class KeypointRegion {
 public:
  using Scalar = Scalar_;
  using Vector2 = Eigen::Matrix<Scalar, 2, 1>;
  using Matrix2 = Eigen::Matrix<Scalar, 2, 2>;

  KeypointRegion() = default;

  /// Ball of radius `r` pixels around `center`.
  static KeypointRegion ball(const Vector2& center, Scalar radius) {
    if (!detail::all_finite(center)) detail::throw_invalid("keypoint region center is not finite");
    if (!(radius > Scalar(0)) || !std::isfinite(static_cast<double>(radius)))
      detail::throw_invalid("keypoint region radius must be positive and finite", radius);
    // The shape r^2 I and its determinant r^4 must be representable (r within ~[1e-77, 1e77] px for
    // double): r^2 = inf would make every membership test NaN, r^2 = 0 a division by zero.
    detail::check_spd2(Matrix2(Matrix2::Identity() * radius * radius), "keypoint region shape (radius^2 I)");
    KeypointRegion k;
    k.center_ = center;
    k.shape_ = Matrix2::Identity() * radius * radius;
    k.kind_ = RegionShape::Ball;
    k.bounded_ = true;
    return k;
  }
  /// Ellipse with SPD shape matrix S (pixels^2).
  static KeypointRegion ellipse(const Vector2& center, const Matrix2& shape) {
    if (!detail::all_finite(center)) detail::throw_invalid("keypoint region center is not finite");
    detail::check_spd2(shape, "keypoint region shape");
    KeypointRegion k;
    k.center_ = center;
    k.shape_ = shape;
    k.shape_(1, 0) = shape(0, 1);
    k.kind_ = RegionShape::Ellipse;
    k.bounded_ = true;
    return k;
  }
  /// The whole image plane: what an infinite conformal quantile means.
  static KeypointRegion unbounded(const Vector2& center, RegionShape kind) {
    KeypointRegion k;
    k.center_ = center;
    k.shape_ = Matrix2::Identity() * std::numeric_limits<Scalar>::infinity();
    k.kind_ = kind;
    k.bounded_ = false;
    return k;
  }

  const Vector2& center() const { return center_; }
  /// S; infinite entries when !bounded().
  const Matrix2& shape() const { return shape_; }
  RegionShape kind() const { return kind_; }
  bool bounded() const { return bounded_; }

  /// (x - c)^T S^-1 (x - c); 0 for an unbounded region.
  Scalar mahalanobis_squared(const Vector2& x) const {
    if (!bounded_) return Scalar(0);
    return detail::whiten2(shape_, Vector2(x - center_)).squaredNorm();
  }
  bool contains(const Vector2& x) const { return mahalanobis_squared(x) <= Scalar(1); }

  /// Radius of the disc of equal area, det(S)^(1/4) (the ball's radius for a ball).
  Scalar equivalent_radius() const {
    if (!bounded_) return std::numeric_limits<Scalar>::infinity();
    using std::sqrt;
    // det(S)^(1/4) = sqrt(l00 l11) with S = L L^T: no overflow of the determinant.
    const Scalar l00 = sqrt(shape_(0, 0));
    const Scalar l10 = shape_(0, 1) / l00;
    const Scalar r = shape_(1, 1) - l10 * l10;
    return sqrt(l00 * sqrt(r > Scalar(0) ? r : Scalar(0)));
  }
  /// Largest semi-axis sqrt(lambda_max(S)).
  Scalar max_radius() const {
    if (!bounded_) return std::numeric_limits<Scalar>::infinity();
    using std::sqrt;
    // Halves before sums and hypot: the entries may be near the top of the floating-point range.
    const Scalar m = Scalar(0.5) * shape_(0, 0) + Scalar(0.5) * shape_(1, 1);
    const Scalar h = Scalar(0.5) * shape_(0, 0) - Scalar(0.5) * shape_(1, 1);
    return sqrt(m + detail::hypot2(h, shape_(0, 1)));
  }
  /// Shrinks the region (keeping its shape) so that max_radius() <= cap. The paper caps at the image diagonal.
  void cap_radius(Scalar cap) {
    if (!(cap > Scalar(0)) || !std::isfinite(static_cast<double>(cap)))
      detail::throw_invalid("radius cap must be positive and finite", cap);
    detail::check_spd2(Matrix2(Matrix2::Identity() * cap * cap), "radius cap (cap^2 I)");
    if (!bounded_) {
      shape_ = Matrix2::Identity() * cap * cap;
      bounded_ = true;
      return;
    }
    const Scalar r = max_radius();
    if (r > cap) {
      Matrix2 capped = shape_ * ((cap / r) * (cap / r));
      // A very elongated ellipse capped hard can leave the representable range (its minor axis
      // underflows): refuse rather than return a degenerate region.
      detail::check_spd2(capped, "capped keypoint region shape");
      shape_ = capped;
    }
  }

 private:
  Vector2 center_ = Vector2::Zero();
  Matrix2 shape_ = Matrix2::Identity();
  RegionShape kind_ = RegionShape::Ball;
  bool bounded_ = true;
};

template <class Scalar>
using KeypointRegions = std::vector<KeypointRegion<Scalar>>;

/// True when every keypoint lies in its region (the event the conformal guarantee is about).
template <class Scalar, class Points>
bool all_contained(const KeypointRegions<Scalar>& regions, const Points& keypoints) {
  if (static_cast<std::size_t>(keypoints.size()) != regions.size())
    detail::throw_invalid("keypoint count does not match region count", keypoints.size());
  for (std::size_t n = 0; n < regions.size(); ++n)
    if (!regions[n].contains(keypoints[n])) return false;
  return true;
}

}  // namespace conformal_pose
