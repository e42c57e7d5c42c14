/// @file
/// A calibrated keypoint region: the ellipse {x : (x - c)^T S^-1 (x - c) <= 1} (a ball when S = r^2 I),
/// or the whole plane when the conformal quantile is infinite.
///
/// Read next: `conformal_pose/scores/nonconformity_scores.hpp` (which region each score's quantile
/// calibrates) and `conformal_pose/propagation/pose_region.hpp` (how the keypoint regions become a
/// pose region).
#pragma once

#include <cmath>
#include <limits>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Eigenvalues>

#include "conformal_pose/keypoints/keypoint_gaussian.hpp"

namespace conformal_pose {

/// The family of a keypoint region, fixed by the score: Ball (shape r^2 I) or Ellipse (any SPD shape).
enum class RegionShape { Ball, Ellipse };

/// A calibrated keypoint region: ellipse (x - c)^T S^-1 (x - c) <= 1 in pixels, or the whole plane.
/// Invariant: when bounded, center finite and S SPD within the floating-point range.
/// @tparam Scalar_ floating-point type (double or float).
template <class Scalar_>
class KeypointRegion {
 public:
  using Scalar = Scalar_;                       ///< scalar type
  using Vector2 = Eigen::Matrix<Scalar, 2, 1>;  ///< image point (u, v), px
  using Matrix2 = Eigen::Matrix<Scalar, 2, 2>;  ///< shape matrix S, px^2

  /// The unit ball (radius 1 px) at (0, 0), bounded.
  KeypointRegion() = default;

  /// Ball of radius `radius` pixels around `center`.
  /// @param center ball centre, px; finite.
  /// @param radius radius, px; positive and finite, with radius^2 and radius^4 representable
  ///   (about [1e-77, 1e77] px for double).
  /// @return the ball, kind() == Ball, shape radius^2 I.
  /// @throws conformal_pose::invalid_argument for a non-finite centre or a radius outside the above.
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
  /// @param center ellipse centre, px; finite.
  /// @param shape S, px^2: finite, symmetric to a relative tolerance, positive definite, in range;
  ///   stored with S(1,0) := S(0,1).
  /// @return the ellipse, kind() == Ellipse.
  /// @throws conformal_pose::invalid_argument when `center` or `shape` violates the above.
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
  /// @param center reference point (the prediction's mean), px; not checked, used if the region is
  ///   later capped (cap_radius()).
  /// @param kind the shape family the score would have given.
  /// @return an unbounded region: contains() is true everywhere, radii are +inf.
  static KeypointRegion unbounded(const Vector2& center, RegionShape kind) {
    KeypointRegion k;
    k.center_ = center;
    k.shape_ = Matrix2::Identity() * std::numeric_limits<Scalar>::infinity();
    k.kind_ = kind;
    k.bounded_ = false;
    return k;
  }

  /// @return the centre c, px.
  const Vector2& center() const { return center_; }
  /// S; infinite entries when !bounded().
  /// @return the shape matrix, px^2.
  const Matrix2& shape() const { return shape_; }
  /// @return the shape family (Ball or Ellipse), kept for unbounded regions too.
  RegionShape kind() const { return kind_; }
  /// @return false for the whole plane (infinite quantile), true otherwise.
  bool bounded() const { return bounded_; }

  /// (x - c)^T S^-1 (x - c); 0 for an unbounded region.
  /// @param x image point, px.
  /// @return the squared Mahalanobis distance, unitless (computed by Cholesky whitening: no
  ///   overflow of S^-1); NaN for a NaN x in a bounded region.
  Scalar mahalanobis_squared(const Vector2& x) const {
    if (!bounded_) return Scalar(0);
    return detail::whiten2(shape_, Vector2(x - center_)).squaredNorm();
  }
  /// Membership test, boundary included.
  /// @param x image point, px.
  /// @return mahalanobis_squared(x) <= 1: always true for an unbounded region; false for a NaN x
  ///   in a bounded one.
  bool contains(const Vector2& x) const { return mahalanobis_squared(x) <= Scalar(1); }

  /// Radius of the disc of equal area, det(S)^(1/4) (the ball's radius for a ball).
  /// @return the radius, px; +inf when unbounded.
  Scalar equivalent_radius() const {
    if (!bounded_) return std::numeric_limits<Scalar>::infinity();
    using std::sqrt;
    // det(S)^(1/4) = sqrt(l00 l11) with S = L L^T: no overflow of the determinant, and positive for
    // every shape check_spd2 accepts.
    const detail::Cholesky2<Scalar> L = detail::cholesky2(shape_);
    return sqrt(L.l00 * L.l11);
  }
  /// Largest semi-axis sqrt(lambda_max(S)).
  /// @return the semi-axis, px; +inf when unbounded.
  Scalar max_radius() const {
    if (!bounded_) return std::numeric_limits<Scalar>::infinity();
    using std::sqrt;
    // Halves before sums and hypot: the entries may be near the top of the floating-point range.
    const Scalar m = Scalar(0.5) * shape_(0, 0) + Scalar(0.5) * shape_(1, 1);
    const Scalar h = Scalar(0.5) * shape_(0, 0) - Scalar(0.5) * shape_(1, 1);
    return sqrt(m + detail::hypot2(h, shape_(0, 1)));
  }
  /// Shrinks the region (keeping its shape) so that max_radius() <= cap. The paper caps at the image diagonal.
  /// A region already within the cap is unchanged; an unbounded one becomes the ball of radius cap
  /// around center() (kind() unchanged).
  /// @param cap largest allowed semi-axis, px; positive and finite, cap^2 representable.
  /// @throws conformal_pose::invalid_argument for a bad cap, or when the capped shape would leave
  ///   the floating-point range (a very elongated ellipse); the region is unchanged then.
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

/// The regions of all keypoints of one image, in keypoint order.
template <class Scalar>
using KeypointRegions = std::vector<KeypointRegion<Scalar>>;

/// True when every keypoint lies in its region (the event the conformal guarantee is about).
/// @tparam Points indexable container of 2-vectors with size().
/// @param regions one region per keypoint.
/// @param keypoints points to test, px; same count and order.
/// @return true when regions[n].contains(keypoints[n]) for every n (true for an empty pair).
/// @throws conformal_pose::invalid_argument when the counts differ.
template <class Scalar, class Points>
bool all_contained(const KeypointRegions<Scalar>& regions, const Points& keypoints) {
  if (static_cast<std::size_t>(keypoints.size()) != regions.size())
    detail::throw_invalid("keypoint count does not match region count", keypoints.size());
  for (std::size_t n = 0; n < regions.size(); ++n)
    if (!regions[n].contains(keypoints[n])) return false;
  return true;
}

}  // namespace conformal_pose
