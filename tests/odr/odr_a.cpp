// Two translation units include every header: a non-inline definition in a header breaks the link.
#include "conformal_pose/conformal_pose.hpp"
#include "conformal_pose/visualization/instance_svg.hpp"  // not in the umbrella (not the pipeline)
#include "conformal_pose/calibration/conformal_quantile.hpp"

double odr_a() { return conformal_pose::conformal_quantile(std::vector<double>{1, 2, 3, 4}, 0.25).quantile; }
