// libFuzzer target: the pose side of the core API fed hostile doubles and degenerate geometry:
// epnp, solve_p3p, refine_pose, the IFT (fast and generic), make_pose_region, calibrate_pose_scales,
// DeterministicPoseRegion::estimate and mean_reprojection_error_px.
// Allowed outcomes: conformal_pose::invalid_argument, a result whose status is not success, or a
// success whose every number is finite (rotations orthonormal, volumes >= 0). Anything else aborts.
#include <array>
#include <cmath>
#include <limits>
#include <string>
#include <vector>

#include <Eigen/Eigenvalues>

#include "conformal_pose/camera/pinhole.hpp"
#include "conformal_pose/ift/ift.hpp"
#include "conformal_pose/metrics/metrics.hpp"
#include "conformal_pose/pipeline/deterministic_region.hpp"
#include "conformal_pose/pnp/epnp.hpp"
#include "conformal_pose/pnp/p3p.hpp"
#include "conformal_pose/pnp/refine.hpp"
#include "conformal_pose/propagation/pose_region.hpp"
#include "conformal_pose/scores/nonconformity_scores.hpp"
#include "conformal_pose/rotation/so3.hpp"
#include "fuzz_common.hpp"

namespace cp = conformal_pose;
using cp_fuzz::require;
using cp_fuzz::require_finite;
using cp_fuzz::require_rotation;

namespace {

struct Scene {
  cp::PinholeCamera<double> cam{572.4114, 573.57043, 325.2611, 242.04899};
  std::vector<Eigen::Vector3d> points;
  std::vector<Eigen::Vector2d> keypoints;
  std::vector<Eigen::Matrix2d> covs;  // SPD (construction checked), one per keypoint
  cp::KeypointPrediction<double> predictions;
  cp::KeypointRegions<double> regions;
  cp::Pose<double> truth;
  std::uint8_t layout = 0;
  bool nominal_geometry = false;  // default camera, default 5 cm scale: the pose is well determined
};

Scene decode(cp_fuzz::Reader& in) {
  Scene s;
  const bool custom_camera = in.byte() < 64;
  if (custom_camera) {
    try {
      s.cam = cp::PinholeCamera<double>(in.real(600, 500), in.real(600, 500), in.real(320, 300), in.real(240, 200),
                                        in.flag() ? 0.0 : in.real(0, 1));
    } catch (const cp::invalid_argument&) {
    }
  }
  const std::size_t N = in.integer<std::size_t>(0, 12);
  const std::uint8_t layout = in.byte() % 8;
  const bool default_scale = in.flag();
  const double scale = default_scale ? 0.05 : in.real(0.05, 0.05);
  s.layout = layout;
  s.nominal_geometry = !custom_camera && default_scale && (layout == 0 || layout >= 6);
  for (std::size_t n = 0; n < N; ++n) {
    Eigen::Vector3d p(in.real(0, 1), in.real(0, 1), in.real(0, 1));
    switch (layout) {
      case 1: p.z() = 0.0; break;                                  // planar
      case 2: p.y() = p.z() = 0.0; break;                          // collinear
      case 3: if (n > 0) p = s.points[0] / scale; break;           // coincident
      case 4: if (n % 2 == 1) p = s.points[n - 1] / scale; break;  // duplicated pairs
      case 5: p.z() *= 1e-9; break;                                // nearly planar
      default: break;
    }
    s.points.push_back(p * scale);
  }
  const Eigen::Vector3d w(in.real(0, 3), in.real(0, 3), in.real(0, 3));
  s.truth.R = cp::so3_exp(w);
  if (!cp::all_finite(s.truth.R)) s.truth.R.setIdentity();
  s.truth.t = Eigen::Vector3d(in.real(0, 0.1), in.real(0, 0.1), in.real(0.8, 0.5));
  const bool raw_pixels = in.byte() < 32;
  for (std::size_t n = 0; n < N; ++n) {
    const Eigen::Vector3d pc = s.truth.transform(s.points[n]);
    Eigen::Vector2d x = raw_pixels ? Eigen::Vector2d(in.real(320, 320), in.real(240, 240)) : s.cam(pc);
    x += Eigen::Vector2d(in.real(0, 2), in.real(0, 2));
    s.keypoints.push_back(x);
  }
  const bool balls = in.flag();
  for (std::size_t n = 0; n < N; ++n) {
    Eigen::Matrix2d S;
    S << in.real(4, 3), 0.0, 0.0, in.real(4, 3);
    if (in.flag()) S(0, 1) = S(1, 0) = in.real(0, 1);
    const double q = in.flag() ? 3.0 : in.real(3, 3);
    try {
      if (balls) {
        s.regions.push_back(cp::KeypointRegion<double>::ball(s.keypoints[n], std::sqrt(std::abs(S(0, 0))) * q));
        s.covs.push_back(s.regions.back().shape());
        s.predictions.emplace_back(s.keypoints[n], s.regions.back().shape());
      } else {
        s.predictions.emplace_back(s.keypoints[n], S);
        s.covs.push_back(S);
        s.regions.push_back(cp::score_region<cp::MahalanobisScore>(s.predictions.back(), q));
      }
    } catch (const cp::invalid_argument&) {
      // Keep sizes consistent with a harmless fallback; the hostile value was exercised.
      const Eigen::Vector2d c = cp::all_finite(s.keypoints[n]) ? s.keypoints[n] : Eigen::Vector2d::Zero();
      s.keypoints[n] = c;
      s.predictions.resize(n);
      s.regions.resize(n);
      s.covs.resize(n);
      s.predictions.emplace_back(c, Eigen::Matrix2d::Identity());
      s.regions.push_back(cp::KeypointRegion<double>::ball(c, 3.0));
      s.covs.push_back(Eigen::Matrix2d::Identity() * 9.0);
    }
  }
  return s;
}

template <class Loss>
std::vector<cp::PinholeReprojectionTerm<Loss>> terms_for(const Scene& s, const Loss& loss) {
  std::vector<cp::PinholeReprojectionTerm<Loss>> t(s.points.size());
  for (std::size_t n = 0; n < t.size(); ++n) {
    t[n].z = s.points[n];
    t[n].W = s.covs[n].inverse();
    t[n].camera = s.cam;
    t[n].loss = loss;
  }
  return t;
}

void check_ift(const cp::IftResult& r, std::size_t n, const char* what) {
  if (!r.ok()) return;
  require(r.J_pose_keypoints.cols() == static_cast<Eigen::Index>(2 * n), std::string(what) + ": J size");
  require_finite(r.J_pose_keypoints, what);
  require_finite(r.H_yy, what);
  require_finite(r.condition_number, what);
  require_finite(r.gradient_norm, what);
}

template <class Param>
void check_region(const cp::PoseRegion<Param>& r, const char* what) {
  if (!r.ok()) return;
  require_rotation(r.pose.R, what);
  require_finite(r.pose.t, what);
  require_finite(r.covariance, what);
  for (const cp::Ellipsoid3* e : {&r.rotation, &r.translation}) {
    require_finite(e->center, what);
    require_finite(e->shape, what);
    require(!std::isnan(e->scale) && e->scale > 0.0, std::string(what) + ": scale NaN or not positive");
    if (r.status == cp::PoseRegionStatus::Success) {
      require(e->bounded(), std::string(what) + ": Success but unbounded");
      const double v = e->volume();
      require(std::isfinite(v) && v >= 0.0, std::string(what) + ": volume not finite");
      require_finite(e->semi_axes(), what);
    }
  }
}

template <class Param, class Loss>
void fuzz_pipeline(const Scene& s, cp_fuzz::Reader& in, const Loss& loss) {
  typename cp::DeterministicPoseRegion<Param, Loss>::Options opt;
  opt.loss = loss;
  const std::uint8_t rule = in.byte() % 3;
  opt.region.rule = rule == 0 ? cp::RegionRule::Unit : rule == 1 ? cp::RegionRule::Linearized : cp::RegionRule::PoseConformal;
  if (rule == 2) opt.region.scales = {in.real(3, 3), in.real(3, 3)};
  if (in.flag()) opt.hessian = cp::HessianKind::GaussNewton;
  try {
    cp::DeterministicPoseRegion<Param, Loss> est(s.cam, s.points, opt);
    cp::Pose<double> init = s.truth;
    const bool use_init = in.byte() < 40;
    const auto& r = in.flag() ? est.estimate(s.predictions, s.regions, use_init ? &init : nullptr)
                              : est.estimate(s.regions, use_init ? &init : nullptr);
    if (!r.ok()) return;
    require_rotation(r.pose().R, "pipeline pose");
    require_finite(r.pose().t, "pipeline pose");
    require_finite(r.refine.cost, "pipeline refine cost");
    require_finite(r.refine.gradient_norm, "pipeline gradient");
    check_ift(r.ift, s.points.size(), "pipeline IFT");
    require(r.ift.ok() && r.refine.ok(), "pipeline success without IFT / refine success");
    check_region(r.region, "pipeline region");
    const auto rec = cp::make_pose_calibration_record(r.region, s.truth);
    const auto c = cp::calibrate_pose_scales({rec, rec, rec}, 0.5);
    require(!std::isnan(c.scales.rotation) && !std::isnan(c.scales.translation), "pose scales NaN");
    const auto J = cp::to_parameterization<Param>(r.ift.J_pose_keypoints, r.pose().R);
    if (r.region.status == cp::PoseRegionStatus::Success) require_finite(J, "J_param");
  } catch (const cp::invalid_argument&) {
  }
}

// Oracle: a refine success is stationary. The gradient is recomputed by a fresh linearization
// of the same terms at the returned pose (outside the LM loop), and must pass the documented
// relative test |g| <= gradient_tolerance * gradient_scale (pnp/refine.hpp); the reported gradient
// norm must be that gradient's.
template <class Loss>
void require_stationary(const std::vector<cp::PinholeReprojectionTerm<Loss>>& terms,
                        const std::vector<Eigen::Vector2d>& keypoints, const cp::RefineResult<double>& r, const char* what) {
  cp::Linearization lin;
  const cp::PinholeTermsView<Loss> view{terms.data(), keypoints.data(), terms.size()};
  const bool ok = view.linearize(r.pose, cp::HessianKind::Exact, lin);
  require(ok && lin.ok(), std::string(what) + ": success, but the objective does not linearize at the returned pose");
  const double g = lin.gradient.norm(), tol = cp::RefineOptions{}.gradient_tolerance * lin.gradient_scale;
  require(g <= tol, std::string(what) + ": success, but |g| = " + cp_fuzz::num(g) + " > " + cp_fuzz::num(tol));
  require(std::abs(g - r.gradient_norm) <= 1e-12 * (g + r.gradient_norm) + 1e-300,
          std::string(what) + ": reported gradient_norm " + cp_fuzz::num(r.gradient_norm) + " is not the gradient's " +
              cp_fuzz::num(g));
}

// Oracle: noise-free keypoints (exact projections of the truth) and a start near the truth. A
// success has zero residual; on the nominal geometry (default camera and 5 cm object, a general
// layout of >= 6 points 0.1 to 10 m in front of the camera, spanning more than 10 px each way) the
// zero-residual pose is unique, so a success must BE the truth.
void fuzz_noise_free(const Scene& s, cp_fuzz::Reader& in) {
  const std::size_t N = s.points.size();
  if (N < 4) return;
  std::vector<Eigen::Vector2d> exact(N);
  double min_depth = std::numeric_limits<double>::infinity(), max_depth = 0.0;
  for (std::size_t n = 0; n < N; ++n) {
    const Eigen::Vector3d pc = s.truth.transform(s.points[n]);
    min_depth = std::min(min_depth, pc.z());
    max_depth = std::max(max_depth, pc.z());
    exact[n] = s.cam(pc);
    if (!cp::all_finite(exact[n])) return;
  }
  if (!(min_depth > 0.1)) return;
  const cp::HuberLoss huber(1.345);
  std::vector<cp::PinholeReprojectionTerm<cp::HuberLoss>> terms(N);
  for (std::size_t n = 0; n < N; ++n) {
    terms[n].z = s.points[n];
    terms[n].W = Eigen::Matrix2d::Identity();
    terms[n].camera = s.cam;
    terms[n].loss = huber;
  }
  // A start within ~3 degrees and 1 cm of the truth (bytes pick the direction).
  const Eigen::Vector3d dw(in.real_in(-0.05, 0.05), in.real_in(-0.05, 0.05), in.real_in(-0.05, 0.05));
  const Eigen::Vector3d dt(in.real_in(-0.01, 0.01), in.real_in(-0.01, 0.01), in.real_in(-0.01, 0.01));
  if (!cp::all_finite(dw) || !cp::all_finite(dt) || dw.norm() > 0.05 || dt.norm() > 0.01) return;
  const cp::Pose<double> start{cp::so3_exp(dw) * s.truth.R, s.truth.t + dt};
  try {
    const auto r = cp::refine_pose(terms, exact, start);
    if (!r.ok()) return;
    require_stationary(terms, exact, r, "noise-free refine");
    const double err = cp::mean_reprojection_error_px(s.cam, r.pose, s.points, exact);
    // "General" also needs a well-spread cloud: the hostile doubles (0, repeated values) make
    // coincident, collinear or flat sets, whose zero-residual pose is not unique.
    Eigen::Vector3d mean = Eigen::Vector3d::Zero();
    for (const auto& p : s.points) mean += p;
    mean /= double(N);
    Eigen::Matrix3d scatter = Eigen::Matrix3d::Zero();
    for (const auto& p : s.points) scatter += (p - mean) * (p - mean).transpose();
    const Eigen::Vector3d ev = Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(scatter / double(N)).eigenvalues();
    const bool spread = cp::all_finite(ev) && ev(0) > 0.1 * ev(2) && std::sqrt(ev(0)) > 0.005 && std::sqrt(ev(2)) < 1.0;
    // And a pose the image determines: a far object (the hostile doubles put it at 1e150 m) projects
    // every point onto the principal point, where a whole family of poses has zero residual.
    Eigen::Vector2d lo = exact[0], hi = exact[0];
    for (const auto& x : exact) lo = lo.cwiseMin(x), hi = hi.cwiseMax(x);
    const bool visible = max_depth < 10.0 && (hi - lo).minCoeff() > 10.0;
    const bool general = s.nominal_geometry && N >= 6 && spread && visible;
    if (general) {
      require(err < 1e-6, "noise-free refine: success with mean reprojection error " + cp_fuzz::num(err) + " px");
      const double dR = (r.pose.R - s.truth.R).norm(), dT = (r.pose.t - s.truth.t).norm();
      require(dR < 1e-6 && dT < 1e-6 * (1.0 + s.truth.t.norm()),
              "noise-free refine: success away from the truth (|dR| " + cp_fuzz::num(dR) + ", |dt| " + cp_fuzz::num(dT) +
                  ")");
    }
  } catch (const cp::invalid_argument&) {
  }
}

void fuzz_solvers(const Scene& s, cp_fuzz::Reader& in) {
  const std::size_t N = s.points.size();
  // EPnP, weighted or not.
  std::vector<double> weights(N);
  for (auto& w : weights) w = in.flag() ? 1.0 : in.real(1, 1);
  cp::EpnpResult<double> e;
  try {
    e = cp::epnp(s.cam, s.points, s.keypoints, in.flag() ? &weights : nullptr);
    if (e.ok()) {
      require_rotation(e.pose.R, "epnp pose");
      require_finite(e.pose.t, "epnp pose");
      require_finite(e.reprojection_rms_px, "epnp rms");
    }
  } catch (const cp::invalid_argument&) {
  }
  // P3P on the first three.
  if (N >= 3) {
    std::array<Eigen::Vector2d, 3> px{s.keypoints[0], s.keypoints[1], s.keypoints[2]};
    std::array<Eigen::Vector3d, 3> pts{s.points[0], s.points[1], s.points[2]};
    std::array<cp::Pose<double>, 4> sols;
    const int k = cp::solve_p3p(s.cam, px, pts, sols);
    require(k >= 0 && k <= 4, "p3p solution count");
    for (int i = 0; i < k; ++i) {
      require_rotation(sols[static_cast<std::size_t>(i)].R, "p3p pose");
      require_finite(sols[static_cast<std::size_t>(i)].t, "p3p pose");
    }
  }
  // LM refinement from EPnP or the truth, then both IFT paths at the refined pose.
  const double delta = in.flag() ? 1.345 : std::abs(in.real(1, 1)) + 1e-3;
  if (!std::isfinite(delta)) {  // refusing it is the contract (invalid_argument), not a crash
    try {
      const cp::HuberLoss bad(delta);
      cp_fuzz::fail("HuberLoss accepted a non-finite delta");
    } catch (const cp::invalid_argument&) {
    }
    return;
  }
  const cp::HuberLoss huber(delta);
  const auto terms = terms_for(s, huber);
  cp::Pose<double> start = e.ok() && in.flag() ? e.pose : s.truth;
  if (in.byte() < 16) start.t = Eigen::Vector3d(in.real(0, 1), in.real(0, 1), in.real(0, 1));
  try {
    const auto r = cp::refine_pose(terms, s.keypoints, start);
    if (!r.ok()) return;
    require_stationary(terms, s.keypoints, r, "refine");
    require_rotation(r.pose.R, "refine pose");
    require_finite(r.pose.t, "refine pose");
    require_finite(r.cost, "refine cost");
    require_finite(r.gradient_norm, "refine gradient");
    const auto fast = cp::ift_jacobian_fast(terms, s.keypoints, r.pose);
    check_ift(fast, N, "IFT fast");
    if (in.flag()) {
      const auto generic = cp::ift_jacobian(terms, s.keypoints, r.pose);
      check_ift(generic, N, "IFT generic");
    }
    if (fast.ok()) {
      cp::PoseRegionOptions po;
      po.rule = in.flag() ? cp::RegionRule::Linearized : cp::RegionRule::Unit;
      check_region(cp::make_pose_region<cp::Tangent>(r.pose, fast.J_pose_keypoints, s.regions, po), "region tangent");
      check_region(cp::make_pose_region<cp::EulerZYX>(r.pose, fast.J_pose_keypoints, s.regions, po), "region euler");
      check_region(cp::make_pose_region<cp::AxisAngle>(r.pose, fast.J_pose_keypoints, s.regions, po), "region axis-angle");
    }
    const double err = cp::mean_reprojection_error_px(s.cam, r.pose, s.points, s.keypoints);
    require(!std::isnan(err) && err >= 0.0, "mean_reprojection_error_px NaN or negative");
  } catch (const cp::invalid_argument&) {
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size == 0) return 0;
  const std::uint8_t what = data[0];  // the first byte picks the entry point (seed names say which)
  cp_fuzz::Reader in(data + 1, size - 1);
  const Scene s = decode(in);
  switch (what % 3) {
    case 0:
      fuzz_solvers(s, in);
      fuzz_noise_free(s, in);
      break;
    case 1: fuzz_pipeline<cp::Tangent>(s, in, cp::HuberLoss(1.345)); break;
    default: fuzz_pipeline<cp::EulerZYX>(s, in, cp::QuadraticLoss{}); break;
  }
  return 0;
}
