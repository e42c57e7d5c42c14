// Plugging your own PnP objective into the whole estimator: a lens with radial-tangential distortion
// and a Cauchy loss on the whitened residual. Nothing here is built in: the term below is the whole
// contract (objective/reprojection_term.hpp), the autodiff adapter (objective/term_objective.hpp)
// differentiates it twice, and the undistorting EPnP initializer (pnp/initializers.hpp) starts it.
#include <cstdio>
#include <random>
#include <vector>

#include "conformal_pose/camera/radial_tangential.hpp"
#include "conformal_pose/conformal_pose.hpp"

using namespace conformal_pose;

// One correspondence: cost of pose (R, t) for keypoint x. Templated on T so autodiff passes through.
struct DistortedCauchyTerm {
  RadialTangentialCamera<double> camera;
  Eigen::Vector3d z;                              // object point (m)
  Eigen::Matrix2d W = Eigen::Matrix2d::Identity();  // Sigma^-1 (px^-2): the estimator sets it per image
  double c = 2.0;                                 // Cauchy scale, whitened units

  template <class T>
  T operator()(const Eigen::Matrix<T, 3, 3>& R, const Eigen::Matrix<T, 3, 1>& t, const Eigen::Matrix<T, 2, 1>& x) const {
    using std::log;
    // times_constant(x, c) is x * c; under the IFT's nested autodiff it scales the stored numbers
    // instead of paying the product rule for a constant (x * T(c) is right too; bench_ift measures
    // the built-in term written that way at 2.5x the time).
    Eigen::Matrix<T, 3, 1> p;
    for (int i = 0; i < 3; ++i)
      p(i) = times_constant(R(i, 0), z(0)) + times_constant(R(i, 1), z(1)) + times_constant(R(i, 2), z(2)) + t(i);
    const Eigen::Matrix<T, 2, 1> r = camera(p) - x;
    const T s = times_constant(r(0) * r(0), W(0, 0)) + times_constant(r(0) * r(1), W(0, 1) + W(1, 0)) +
                times_constant(r(1) * r(1), W(1, 1));
    return times_constant(log(T(1) + times_constant(s, 1.0 / (c * c))), c * c / 2);
  }
};

int main() {
  // LINEMOD-like intrinsics with a mild barrel distortion (k1, k2, p1, p2, k3).
  const PinholeCamera<double> pinhole(572.4114, 573.57043, 325.2611, 242.04899);
  RadialTangentialCamera<double>::Coefficients k;
  k << -0.12, 0.03, 1e-4, -2e-4, 0.0;
  const RadialTangentialCamera<double> camera(pinhole, k);

  // A duck-sized object 0.9 m away, 9 keypoints predicted with 2 px standard deviation.
  std::mt19937_64 rng(3);
  std::normal_distribution<double> g(0.0, 1.0);
  const Pose<double> truth{so3_exp(Eigen::Vector3d(0.3, -0.5, 0.2)), Eigen::Vector3d(0.05, -0.02, 0.9)};
  const double sigma = 2.0;
  std::vector<Eigen::Vector3d> points;
  std::vector<DistortedCauchyTerm> terms;
  KeypointPrediction<double> predictions;
  for (int n = 0; n < 9; ++n) {
    const Eigen::Vector3d z(0.04 * g(rng), 0.04 * g(rng), 0.04 * g(rng));
    points.push_back(z);
    terms.push_back({camera, z});
    const Eigen::Vector2d x = camera(Eigen::Vector3d(truth.transform(z))) + sigma * Eigen::Vector2d(g(rng), g(rng));
    predictions.emplace_back(x, Eigen::Matrix2d(sigma * sigma * Eigen::Matrix2d::Identity()));
  }

  // The whole estimator on YOUR objective, from no start pose: the keypoints are undistorted for
  // EPnP, then Newton-LM on the term (its exact autodiff Hessian), then the IFT on the same term.
  PoseEstimator<TermObjective<DistortedCauchyTerm>, UndistortedEpnpInitializer> estimator(
      TermObjective<DistortedCauchyTerm>(terms), UndistortedEpnpInitializer(camera, points));
  const PoseSolution& s = estimator.estimate(predictions);
  std::printf("initialization: %s; refine: %s after %d iterations, gradient norm %.2e; IFT: %s, condition number %.1f\n",
              to_string(s.init_status), to_string(s.refine.status), s.refine.iterations, s.refine.gradient_norm,
              to_string(s.ift.status), s.ift.condition_number);
  if (!s.ok()) {
    std::printf("estimator failed: %s\n", s.message.c_str());
    return 1;
  }
  std::printf("pose error: %.3f deg, %.2f mm\n", rotation_angle(s.pose().R, truth.R) * Constants<double>::deg_per_rad(),
              1e3 * (s.pose().t - truth.t).norm());

  // Propagate 3-sigma keypoint balls to rotation (tangent chart, deg) and translation (m) ellipsoids.
  KeypointRegions<double> regions;
  for (const auto& p : predictions) regions.push_back(KeypointRegion<double>::ball(p.mean(), 3.0 * sigma));
  PoseRegionOptions opt;
  opt.rule = RegionRule::Linearized;
  const PoseRegion<Tangent> region = estimator.region<Tangent>(regions, opt);
  std::printf("rotation region %.3g deg^3, translation region %.3g m^3; contains the truth: %s / %s\n",
              region.rotation.volume(), region.translation.volume(), region.contains_rotation(truth.R) ? "yes" : "no",
              region.contains_translation(truth.t) ? "yes" : "no");
  return region.ok() ? 0 : 1;
}
