// Compiled mode, checked by check_extern.cmake: a file that uses the pieces itself leaves them to
// conformal_pose::compiled. It runs refine_pose and ift_jacobian on the pinhole objective of a
// built-in loss (as the Monte Carlo baseline does, once per draw), epnp() itself in double and
// float (as bench_pnp_init and the float tests do), and the pinhole estimator through
// pipeline/pose_estimator.hpp alone.
#include <cstddef>
#include <vector>

#include <conformal_pose/ift/ift.hpp>
#include <conformal_pose/pipeline/pose_estimator.hpp>
#include <conformal_pose/pnp/epnp.hpp>
#include <conformal_pose/pnp/initializers.hpp>
#include <conformal_pose/pnp/refine.hpp>

namespace cp = conformal_pose;

template <class Loss>
bool refine_then_differentiate(const cp::PinholeCamera<double>& camera, const std::vector<Eigen::Vector3d>& points,
                               const std::vector<Eigen::Vector2d>& keypoints, const cp::Pose<double>& start) {
  cp::PinholeObjective<Loss> objective(camera, points, Loss());
  for (std::size_t n = 0; n < keypoints.size(); ++n) objective.observe(n, keypoints[n], Eigen::Matrix2d::Identity());
  cp::RefineWorkspace workspace;
  const cp::RefineResult<double> fit = cp::refine_pose(objective, start, cp::RefineOptions{}, workspace);
  cp::IftResult ift;
  cp::ift_jacobian(objective, fit.pose, ift);
  return fit.ok() && ift.ok();
}

bool direct_calls_user_file(const cp::PinholeCamera<double>& camera, const std::vector<Eigen::Vector3d>& points,
                            const cp::KeypointPrediction<double>& predictions, const cp::Pose<double>& start) {
  std::vector<Eigen::Vector2d> keypoints;
  for (const auto& g : predictions) keypoints.push_back(g.mean());
  cp::PoseEstimator<cp::PinholeObjective<cp::QuadraticLoss>, cp::EpnpInitializer> estimator(
      cp::PinholeObjective<cp::QuadraticLoss>(camera, points, cp::QuadraticLoss()), cp::EpnpInitializer(camera, points));
  std::vector<Eigen::Vector3f> points_f;
  std::vector<Eigen::Vector2f> keypoints_f;
  for (std::size_t n = 0; n < points.size(); ++n) {
    points_f.push_back(points[n].cast<float>());
    keypoints_f.push_back(keypoints[n].cast<float>());
  }
  const cp::PinholeCamera<float> camera_f(camera.K().cast<float>());
  return cp::epnp(camera, points, keypoints).ok() && cp::epnp(camera_f, points_f, keypoints_f).ok() &&
         refine_then_differentiate<cp::HuberLoss>(camera, points, keypoints, start) &&
         refine_then_differentiate<cp::CauchyLoss>(camera, points, keypoints, start) && estimator.estimate(predictions).ok();
}
