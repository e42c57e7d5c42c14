// Compile cost: a file of a user's project that includes the umbrella header and uses nothing.
#include <conformal_pose/conformal_pose.hpp>

int main() { return 0; }
