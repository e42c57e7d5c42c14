/// @file
/// A keypoint predictor's output for one keypoint: a 2D Gaussian (mean, covariance) in pixels.
///
/// Read next: `conformal_pose/keypoints/keypoint_region.hpp` (the calibrated region built around a
/// Gaussian) and `conformal_pose/scores/nonconformity_scores.hpp` (how a true keypoint is scored
/// against it).
#pragma once

#include <cmath>
#include <limits>
#include <string>
#include <type_traits>
#include <vector>

#include <Eigen/Core>

#include "conformal_pose/core/common.hpp"

namespace conformal_pose {

namespace detail {

/// The Cholesky factor S = L L^T of a 2x2 S, L = [l00 0; l10 l11]: the one factorization that
/// check_spd2 accepts S by, and whiten2, KeypointRegion's radii and the baselines' samplers use.
template <class Scalar>
struct Cholesky2 {
  Scalar l00;  ///< sqrt(S00)
  Scalar l10;  ///< S01 / l00
  Scalar l11;  ///< sqrt(S11 - l10^2), 0 when that pivot rounds to <= 0
};

/// @param S symmetric 2x2 with S00 > 0 (only S(0,1) of the off-diagonal is read).
/// @return its Cholesky factor; l11 == 0 flags a matrix that is singular to working precision.
template <class Scalar>
Cholesky2<Scalar> cholesky2(const Eigen::Matrix<Scalar, 2, 2>& S) {
  using std::sqrt;
  const Scalar l00 = sqrt(S(0, 0));
  const Scalar l10 = S(0, 1) / l00;
  const Scalar pivot = S(1, 1) - l10 * l10;
  return {l00, l10, sqrt(pivot > Scalar(0) ? pivot : Scalar(0))};
}

/// Throws unless `cov` is finite, symmetric (relative tolerance) and positive definite, both by its
/// determinant and by the Cholesky factor the regions and scores whiten with.
template <class Scalar>
void check_spd2(const Eigen::Matrix<Scalar, 2, 2>& cov, const char* what_text) {
  // The name becomes a std::string on failure only: this runs once per keypoint of every batch.
  const auto what = [what_text] { return std::string(what_text); };
  if (!all_finite(cov)) throw_invalid(what() + " has a non-finite entry");
  const Scalar scale = cov.cwiseAbs().maxCoeff();
  if (!(scale > Scalar(0))) throw_invalid(what() + " is zero, not positive definite");
  using std::abs;
  if (abs(cov(0, 1) - cov(1, 0)) > Constants<Scalar>::spd_tolerance() * scale)
    throw_invalid(what() + " is not symmetric", cov(0, 1) - cov(1, 0));
  const Scalar det = cov(0, 0) * cov(1, 1) - cov(0, 1) * cov(1, 0);
  if (!(cov(0, 0) > Scalar(0)) || !(det > Scalar(0)))
    throw_invalid(what() + " is not positive definite (determinant " + to_string(det) + ")", cov(0, 0));
  // Downstream code divides by det (W = Sigma^-1, Mahalanobis forms) and takes its roots (radii):
  // a determinant that overflowed, or underflowed below the normal range, or an inverse with
  // an infinite entry, would turn into silent infinities, zeros and NaNs there.
  if (!std::isfinite(static_cast<double>(det)) || !(det >= std::numeric_limits<Scalar>::min()) ||
      !std::isfinite(static_cast<double>(scale / det)))
    throw_invalid(what() + " is outside the floating-point range (determinant " + to_string(det) +
                      ", largest entry " + to_string(scale) + ")",
                  det);
  // det > 0 does not imply a positive Cholesky pivot: for S = [a a; a 1] with a = 1 - 2^-53 the
  // determinant is 1.1e-16 but S11 - (S01 / sqrt(S00))^2 rounds to 0, and every membership test
  // and radius of that region was NaN or 0 (found by fuzz_core_calibration). Accept only what the
  // factor downstream can whiten with: l00 l11 > 0 is the equal-area radius squared. The usual,
  // well-conditioned matrix skips the roots: det > tol S00 S11 (tol 1e-9, 1e-5 in float: far above
  // the ~16 ulp by which det and the pivot can round) implies a positive pivot, and S00 / det
  // finite (above) keeps it, det / S00, above 0.
  if (det > Constants<Scalar>::spd_tolerance() * (cov(0, 0) * cov(1, 1))) return;
  const Cholesky2<Scalar> L = cholesky2(cov);
  if (!(L.l00 * L.l11 > Scalar(0)))
    throw_invalid(what() + " is singular to working precision: determinant " + to_string(det) +
                  ", but its Cholesky pivot S11 - S01^2 / S00 rounds to 0");
}

/// L^-1 d for the Cholesky factor S = L L^T of an SPD 2x2 S: |L^-1 d|^2 = d^T S^-1 d without the
/// overflow of the adjugate form (S11 d0^2 - 2 S01 d0 d1 + S00 d1^2, which turns into inf - inf = NaN
/// for a distant d) and without dividing by det.
template <class Scalar>
Eigen::Matrix<Scalar, 2, 1> whiten2(const Eigen::Matrix<Scalar, 2, 2>& S, const Eigen::Matrix<Scalar, 2, 1>& d) {
  const Cholesky2<Scalar> L = cholesky2(S);
  const Scalar y0 = d(0) / L.l00;
  return Eigen::Matrix<Scalar, 2, 1>(y0, (d(1) - L.l10 * y0) / L.l11);
}

/// sqrt(a^2 + b^2) without overflow or underflow of the squares (std::hypot for double and float,
/// the plain formula for other scalars such as autodiff types).
template <class Scalar>
Scalar hypot2(const Scalar& a, const Scalar& b) {
  if constexpr (std::is_floating_point<Scalar>::value) {
    // std::hypot is ~10x slower than the plain formula (glibc's is correctly rounded), so use it
    // only where a^2 + b^2 over- or underflows (and for NaN, which fails both comparisons).
    const Scalar s2 = a * a + b * b;
    if (s2 >= std::numeric_limits<Scalar>::min() && s2 <= std::numeric_limits<Scalar>::max()) return std::sqrt(s2);
    return std::hypot(a, b);
  } else {
    using std::sqrt;
    return sqrt(a * a + b * b);
  }
}

}  // namespace detail

/// N(mean, cov) for one keypoint. Invariant (checked at construction): mean finite, cov SPD.
/// @tparam Scalar_ floating-point type (double or float).
template <class Scalar_>
class KeypointGaussian {
 public:
  using Scalar = Scalar_;                       ///< scalar type
  using Vector2 = Eigen::Matrix<Scalar, 2, 1>;  ///< image point (u, v), px
  using Matrix2 = Eigen::Matrix<Scalar, 2, 2>;  ///< 2x2 covariance, px^2

  /// N((0, 0), I): a placeholder that meets the invariant.
  KeypointGaussian() : mean_(Vector2::Zero()), cov_(Matrix2::Identity()) {}
  /// @param mean predicted keypoint, px; finite.
  /// @param cov covariance, px^2: finite, symmetric to a relative tolerance, positive definite, and
  ///   with a determinant in the normal floating-point range. Stored with cov(1,0) := cov(0,1).
  /// @throws conformal_pose::invalid_argument when `mean` or `cov` violates the above.
  KeypointGaussian(const Vector2& mean, const Matrix2& cov) : mean_(mean), cov_(cov) {
    if (!detail::all_finite(mean)) detail::throw_invalid("keypoint mean is not finite");
    detail::check_spd2(cov, "keypoint covariance");
    cov_(1, 0) = cov_(0, 1);  // exact symmetry downstream
  }
  /// Isotropic Gaussian with standard deviation `sigma` (pixels).
  /// @param mean predicted keypoint, px; finite.
  /// @param sigma standard deviation per axis, px; positive and finite (cov = sigma^2 I).
  /// @return N(mean, sigma^2 I).
  /// @throws conformal_pose::invalid_argument for a bad sigma, a non-finite mean or sigma^2 out of range.
  static KeypointGaussian isotropic(const Vector2& mean, Scalar sigma) {
    if (!(sigma > Scalar(0)) || !std::isfinite(static_cast<double>(sigma)))
      detail::throw_invalid("keypoint sigma must be positive and finite", sigma);
    return KeypointGaussian(mean, Matrix2::Identity() * sigma * sigma);
  }

  /// @return the mean, px.
  const Vector2& mean() const { return mean_; }
  /// @return the covariance Sigma, px^2 (exactly symmetric, SPD).
  const Matrix2& cov() const { return cov_; }
  /// @return det(Sigma), px^4; > 0.
  Scalar det() const { return cov_(0, 0) * cov_(1, 1) - cov_(0, 1) * cov_(1, 0); }

 private:
  Vector2 mean_;
  Matrix2 cov_;
};

/// All keypoints of one image.
template <class Scalar>
using KeypointPrediction = std::vector<KeypointGaussian<Scalar>>;

}  // namespace conformal_pose
