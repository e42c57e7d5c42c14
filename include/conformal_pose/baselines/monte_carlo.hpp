/// @file
/// Monte-Carlo propagation, the sampling peer of the IFT (docs/design.md 2.9): draw keypoints, re-solve the PnP,
/// sample covariance.
///
/// Draw m: x_n^(m) = mu_n + L_n z, z ~ N(0, I2), Sigma_n = L_n L_n^T, for every keypoint n; re-solve
/// the SAME objective the deterministic method minimises, O(y; x) = sum_n rho(r_n^T W_n r_n) with
/// W_n = Sigma_n^-1 (objective/pinhole_objective.hpp), by refine_pose started at the nominal estimate y_hat (the
/// deterministic pose). Each successful re-solve gives a pose (R_m, t_m). Reported:
///  - tangent chart, as the IFT's Tangent region: c_m = (Log(R_m R_hat^T) [deg], t_m [m]);
///  - Euler ZYX, as the IFT's EulerZYX region: c_m = (e_hat + wrap(euler(R_m) - e_hat) [deg], t_m),
///    e_hat = euler(R_hat) (unwrapped around the nominal so that +-180 does not split the cloud);
///  - per chart the sample mean and the unbiased sample covariance (1/(M-1)), 6x6 in the layout of
///    PoseRegion::covariance (rotation block, then translation), and the scale-1 ellipsoids
///    {d : (d - mean)^T Sigma_b^-1 (d - mean) <= 1}, the same form as PoseRegion's Ellipsoid3.
/// The tangent rotation ellipsoid's centre is the mean offset from R_hat (Tangent::center is 0);
/// the Euler one's is the mean unwrapped angle triple.
///
/// As noise -> 0 the sample covariance tends to J Sigma_x J^T, the IFT's Sigma_y, with a relative
/// bias O(sigma^2) (for zero-mean Gaussian x the O(sigma^3) cross term has odd moments only).
/// Comparing like with like: the IFT must see S_n = Sigma_n (KeypointRegion::ellipse(mu_n, Sigma_n))
/// and W_n = Sigma_n^-1, and the loss must be the same. A Huber loss in whitened units is NOT
/// a small-noise limit: whatever sigma, whitened residuals are O(1) and a fixed share of them
/// exceeds delta, so the Huber estimator's Monte-Carlo covariance keeps a finite gap to the IFT's
/// (which linearises at the nominal's own residuals); use QuadraticLoss when checking convergence.
///
/// Balls as Gaussians (the overload taking KeypointRegions): N(centre, S_n), i.e. a ball of radius
/// r is read as an isotropic Gaussian of standard deviation r per axis (Sigma = r^2 I). This is the
/// Sigma_x the deterministic method propagates for balls (docs/design.md 4, `region` on keypoint_balls),
/// so the two are comparable; it is a choice, not a property of the conformal ball.
///
/// Randomness: std::mt19937_64 seeded by MonteCarloOptions::seed, std::normal_distribution (the
/// same seed reproduces the same draws with the same standard library).
#pragma once

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <random>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "conformal_pose/camera/pinhole.hpp"
#include "conformal_pose/core/common.hpp"
#include "conformal_pose/core/pose.hpp"
#include "conformal_pose/ift/ift.hpp"
#include "conformal_pose/keypoints/keypoint_gaussian.hpp"
#include "conformal_pose/keypoints/keypoint_region.hpp"
#include "conformal_pose/objective/pinhole_objective.hpp"
#include "conformal_pose/pnp/refine.hpp"
#include "conformal_pose/propagation/ellipsoid.hpp"
#include "conformal_pose/rotation/euler_zyx.hpp"
#include "conformal_pose/rotation/so3.hpp"

namespace conformal_pose {

struct MonteCarloOptions {
  std::size_t draws = 1000;
  std::uint64_t seed = 0;
  RefineOptions refine{};
  /// Keep the re-solved poses and the keypoint draws that produced them (columns aligned).
  bool keep_samples = false;
};

enum class MonteCarloStatus {
  Success,
  TooFewSamples,  ///< fewer than 2 successful re-solves: no sample covariance
};

inline const char* to_string(MonteCarloStatus s) {
  switch (s) {
    case MonteCarloStatus::Success: return "success";
    case MonteCarloStatus::TooFewSamples: return "too few samples";
  }
  return "unknown";
}

/// Mean, covariance and ellipsoids of the re-solved poses in one chart (degrees, metres).
struct MonteCarloMoments {
  Eigen::Matrix<double, 6, 1> mean = Eigen::Matrix<double, 6, 1>::Zero();  ///< (rotation coords, t)
  Eigen::Matrix<double, 6, 6> covariance = Eigen::Matrix<double, 6, 6>::Zero();
  Ellipsoid3 rotation;     ///< scale 1, centre = mean rotation coordinates
  Ellipsoid3 translation;  ///< scale 1, centre = mean t
};

struct MonteCarloResult {
  MonteCarloStatus status = MonteCarloStatus::TooFewSamples;
  std::string message;
  std::size_t draws = 0;   ///< keypoint draws made
  std::size_t failed = 0;  ///< re-solves that did not reach Success (excluded from the moments)
  Pose<double> nominal;    ///< the start of every re-solve, R_hat and t_hat of the charts
  MonteCarloMoments tangent;    ///< rotation = Log(R R_hat^T) in degrees
  MonteCarloMoments euler_zyx;  ///< rotation = Euler ZYX in degrees, unwrapped around euler(R_hat)
  std::vector<Pose<double>> samples;  ///< successful poses (keep_samples)
  Eigen::MatrixXd keypoint_draws;     ///< 2N x samples.size(): (u1, v1, u2, v2, ...) per column
  bool ok() const { return status == MonteCarloStatus::Success; }
};

namespace detail {

inline void finish_moments(const std::vector<Eigen::Matrix<double, 6, 1>>& c, MonteCarloMoments& m) {
  const double M = static_cast<double>(c.size());
  m.mean.setZero();
  for (const auto& v : c) m.mean += v;
  m.mean /= M;
  m.covariance.setZero();
  for (const auto& v : c) {
    const Eigen::Matrix<double, 6, 1> d = v - m.mean;
    m.covariance.noalias() += d * d.transpose();
  }
  m.covariance /= (M - 1.0);
  m.covariance = (0.5 * (m.covariance + m.covariance.transpose())).eval();
  m.rotation.center = m.mean.head<3>();
  m.rotation.shape = m.covariance.topLeftCorner<3, 3>();
  m.rotation.scale = 1.0;
  m.translation.center = m.mean.tail<3>();
  m.translation.shape = m.covariance.bottomRightCorner<3, 3>();
  m.translation.scale = 1.0;
}

}  // namespace detail

/// Monte-Carlo propagation of keypoint Gaussians (see the file comment). `loss` must be the loss of
/// the deterministic estimate being compared with. Throws invalid_argument on size mismatches,
/// non-finite input, a nominal R that is not a rotation, or draws < 2.
template <class Loss = HuberLoss>
MonteCarloResult monte_carlo_pose(const PinholeCamera<double>& camera, const std::vector<Eigen::Vector3d>& object_points,
                                  const KeypointPrediction<double>& gaussians, const Pose<double>& nominal,
                                  const MonteCarloOptions& options = {}, const Loss& loss = Loss{}) {
  const std::size_t N = object_points.size();
  if (gaussians.size() != N)
    detail::throw_invalid("monte_carlo_pose: keypoint count does not match the " + detail::to_string(N) +
                              " object points",
                          gaussians.size());
  if (options.draws < 2) detail::throw_invalid("monte_carlo_pose: draws must be at least 2", options.draws);
  if (!detail::all_finite(nominal.R) || !detail::all_finite(nominal.t))
    detail::throw_invalid("monte_carlo_pose: nominal pose is not finite");
  for (std::size_t n = 0; n < N; ++n)
    if (!detail::all_finite(object_points[n]))
      detail::throw_invalid("monte_carlo_pose: object point " + detail::to_string(n) + " is not finite");

  // The same objective and weights as the deterministic estimate (PoseEstimator::observe).
  PinholeObjective<Loss> objective(camera, object_points, loss);
  std::vector<Eigen::Matrix2d> W(N), L(N);
  for (std::size_t n = 0; n < N; ++n) {
    const Eigen::Matrix2d& S = gaussians[n].cov();
    double unused_row_scale = 0.0;
    weight_from_covariance(S, W[n], unused_row_scale);
    const detail::Cholesky2<double> C = detail::cholesky2(S);  // l11 > 0: KeypointGaussian's check
    L[n] << C.l00, 0.0, C.l10, C.l11;
  }
  RefineWorkspace workspace;
  std::vector<Eigen::Vector2d> x(N);

  MonteCarloResult res;
  res.nominal = nominal;
  res.draws = options.draws;
  const Eigen::Vector3d e_hat = matrix_to_euler_zyx(nominal.R);
  std::vector<Eigen::Matrix<double, 6, 1>> c_tan, c_eul;
  c_tan.reserve(options.draws);
  c_eul.reserve(options.draws);
  std::vector<Eigen::VectorXd> kept_draws;
  std::mt19937_64 rng(options.seed);
  std::normal_distribution<double> normal(0.0, 1.0);
  for (std::size_t m = 0; m < options.draws; ++m) {
    for (std::size_t n = 0; n < N; ++n) {
      const double z0 = normal(rng), z1 = normal(rng);
      x[n] = gaussians[n].mean() + L[n] * Eigen::Vector2d(z0, z1);
      objective.observe(n, x[n], W[n]);
    }
    const RefineResult<double> r = refine_pose(objective, nominal, options.refine, workspace);
    if (!r.ok()) {
      ++res.failed;
      continue;
    }
    Eigen::Matrix<double, 6, 1> ct, ce;
    ct.head<3>() = so3_log(Eigen::Matrix3d(r.pose.R * nominal.R.transpose())) * Constants<double>::deg_per_rad();
    ct.tail<3>() = r.pose.t;
    ce.head<3>() = e_hat + euler_zyx_difference(Eigen::Vector3d(matrix_to_euler_zyx(r.pose.R)), e_hat);
    ce.tail<3>() = r.pose.t;
    c_tan.push_back(ct);
    c_eul.push_back(ce);
    if (options.keep_samples) {
      res.samples.push_back(r.pose);
      Eigen::VectorXd col(2 * N);
      for (std::size_t n = 0; n < N; ++n) col.segment<2>(2 * static_cast<Eigen::Index>(n)) = x[n];
      kept_draws.push_back(col);
    }
  }
  if (options.keep_samples) {
    res.keypoint_draws.resize(2 * static_cast<Eigen::Index>(N), static_cast<Eigen::Index>(kept_draws.size()));
    for (std::size_t m = 0; m < kept_draws.size(); ++m) res.keypoint_draws.col(static_cast<Eigen::Index>(m)) = kept_draws[m];
  }
  if (c_tan.size() < 2) {
    res.status = MonteCarloStatus::TooFewSamples;
    res.message = detail::to_string(c_tan.size()) + " of " + detail::to_string(options.draws) +
                  " re-solves succeeded; a sample covariance needs 2";
    return res;
  }
  detail::finish_moments(c_tan, res.tangent);
  detail::finish_moments(c_eul, res.euler_zyx);
  res.status = MonteCarloStatus::Success;
  return res;
}

/// Regions read as Gaussians N(centre, S_n): a ball of radius r is std r per axis (see the file comment).
template <class Loss = HuberLoss>
MonteCarloResult monte_carlo_pose(const PinholeCamera<double>& camera, const std::vector<Eigen::Vector3d>& object_points,
                                  const KeypointRegions<double>& regions, const Pose<double>& nominal,
                                  const MonteCarloOptions& options = {}, const Loss& loss = Loss{}) {
  KeypointPrediction<double> g;
  g.reserve(regions.size());
  for (std::size_t n = 0; n < regions.size(); ++n) {
    if (!regions[n].bounded())
      detail::throw_invalid("monte_carlo_pose: keypoint region " + detail::to_string(n) + " is unbounded");
    g.emplace_back(regions[n].center(), regions[n].shape());
  }
  return monte_carlo_pose(camera, object_points, g, nominal, options, loss);
}

}  // namespace conformal_pose
