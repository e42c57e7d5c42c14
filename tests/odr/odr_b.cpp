#include "conformal_pose/conformal_pose.hpp"
#include "conformal_pose/visualization/instance_svg.hpp"  // not in the umbrella (not the pipeline)

double odr_a();
double odr_b() { return conformal_pose::conformal_quantile(std::vector<double>{4, 3, 2, 1}, 0.25).quantile; }

int main() { return odr_a() == 4.0 && odr_b() == 4.0 ? 0 : 1; }
