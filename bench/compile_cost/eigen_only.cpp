// Compile cost, the floor: a file that includes Eigen's dense module and uses nothing.
#include <Eigen/Dense>

int main() { return 0; }
