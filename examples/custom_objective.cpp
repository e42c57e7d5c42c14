// Plugging your own PnP objective into the IFT and the pose region: a lens with radial-tangential
// distortion and a Cauchy loss on the whitened residual. Nothing here is built in: the term below is
// the whole contract (pnp/objective.hpp), and the library differentiates it twice by autodiff.
#include <cstdio>
#include <random>
#include <vector>

#include "conformal_pose/camera/radial_tangential.hpp"
#include "conformal_pose/conformal_pose.hpp"

using namespace conformal_pose;

// One correspondence: cost of pose (R, t) for keypoint x. Templated on T so autodiff passes through.
struct DistortedCauchyTerm {
  RadialTangentialCamera<double> camera;
  Eigen::Vector3d z;      // object point (m)
  double inv_sigma2;      // 1 / predicted variance (px^-2)
  double c = 2.0;         // Cauchy scale, whitened units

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
    const T s = times_constant(r.squaredNorm(), inv_sigma2);
    return times_constant(log(T(1) + times_constant(s, 1.0 / (c * c))), c * c / 2);
  }
};

int main() {
  // LINEMOD-like intrinsics with a mild barrel distortion (k1, k2, p1, p2, k3).
  const PinholeCamera<double> pinhole(572.4114, 573.57043, 325.2611, 242.04899);
  RadialTangentialCamera<double>::Coefficients k;
  k << -0.12, 0.03, 1e-4, -2e-4, 0.0;
  const RadialTangentialCamera<double> camera(pinhole, k);

  // A duck-sized object 0.9 m away, 9 keypoints observed with 2 px noise.
  std::mt19937_64 rng(3);
  std::normal_distribution<double> g(0.0, 1.0);
  Pose<double> truth{so3_exp(Eigen::Vector3d(0.3, -0.5, 0.2)), Eigen::Vector3d(0.05, -0.02, 0.9)};
  const double sigma = 2.0;
  std::vector<DistortedCauchyTerm> terms;
  std::vector<Eigen::Vector2d> x;
  for (int n = 0; n < 9; ++n) {
    const Eigen::Vector3d z(0.04 * g(rng), 0.04 * g(rng), 0.04 * g(rng));
    terms.push_back({camera, z, 1.0 / (sigma * sigma)});
    x.push_back(camera(Eigen::Vector3d(truth.transform(z))) + sigma * Eigen::Vector2d(g(rng), g(rng)));
  }

  // Refine on YOUR objective (Newton-LM with its exact autodiff Hessian), from a rough start.
  Pose<double> start{so3_exp(Eigen::Vector3d(0.05, 0.0, -0.04)) * truth.R, truth.t + Eigen::Vector3d(0.01, 0.01, 0.05)};
  const RefineResult<double> fit = refine_pose_generic(terms, x, start);
  std::printf("refine: %s after %d iterations, gradient norm %.2e\n", to_string(fit.status), fit.iterations, fit.gradient_norm);

  // The IFT on the same objective: J = -H_yy^-1 H_yx, refused unless the gradient is ~0.
  const IftResult ift = ift_jacobian(terms, fit.pose, x);
  std::printf("IFT: %s, condition number %.1f\n", to_string(ift.status), ift.condition_number);
  if (!fit.ok() || !ift.ok()) return 1;

  // Propagate 3-sigma keypoint balls to rotation (tangent chart, deg) and translation (m) ellipsoids.
  KeypointRegions<double> regions;
  for (const auto& xi : x) regions.push_back(KeypointRegion<double>::ball(xi, 3.0 * sigma));
  PoseRegionOptions opt;
  opt.rule = RegionRule::Linearized;
  const PoseRegion<Tangent> region = make_pose_region<Tangent>(fit.pose, ift.J_pose_keypoints, regions, opt);
  std::printf("rotation region %.3g deg^3, translation region %.3g m^3; contains the truth: %s / %s\n",
              region.rotation.volume(), region.translation.volume(), region.contains_rotation(truth.R) ? "yes" : "no",
              region.contains_translation(truth.t) ? "yes" : "no");
  return 0;
}
