// Compiled mode, checked by check_extern.cmake: a file that runs refine_pose and ift_jacobian on
// the pinhole objective of a built-in loss itself (as the Monte Carlo baseline does, once per draw)
// leaves both to conformal_pose::compiled.
#include <cstddef>
#include <vector>

#include <conformal_pose/ift/ift.hpp>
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

bool refine_and_ift_user_file(const cp::PinholeCamera<double>& camera, const std::vector<Eigen::Vector3d>& points,
                              const std::vector<Eigen::Vector2d>& keypoints, const cp::Pose<double>& start) {
  return refine_then_differentiate<cp::HuberLoss>(camera, points, keypoints, start) &&
         refine_then_differentiate<cp::CauchyLoss>(camera, points, keypoints, start);
}
