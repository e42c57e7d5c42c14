// conformal-pose: the library behind a JSON-on-stdin / JSON-on-stdout tool (design.md section 4).
// Any failure: exit code 2, one line on stderr, nothing on stdout.
#include <cstdio>
#include <cstring>
#include <iostream>
#include <iterator>
#include <string>

#include "cli_common.hpp"

namespace cp_cli {
std::string read_stdin() {
  std::string s((std::istreambuf_iterator<char>(std::cin)), std::istreambuf_iterator<char>());
  if (s.find_first_not_of(" \t\r\n") == std::string::npos) throw CliError("stdin: empty input, expected a JSON object");
  return s;
}
}  // namespace cp_cli

namespace {
const char* kUsage =
    "usage: conformal-pose <command> [options] < input.json > output.json\n"
    "commands:\n"
    "  calibrate [--epsilon E] [--score paper-det|scale|mahalanobis|euclidean] [--rule exact|paper]\n"
    "  region [--quantile Q | --calibration FILE] [--score S] [--rotation euler-zyx|tangent|axis-angle]\n"
    "         [--region unit|linearized|pose-conformal] [--pose-calibration FILE] [--loss huber|quadratic]\n"
    "         [--huber-delta D]\n"
    "  calibrate-pose [--epsilon E] [--quantile Q | --calibration FILE] [--score S] [--rotation R]\n"
    "         [--loss huber|quadratic] [--huber-delta D]\n"
    "  sample [--trials M] [--seed S]\n"
    "  evaluate --dataset lmo|speed [--epsilon E] [--out DIR] [--seed S] [--test-per-object K] [--images M]\n"
    "         [--methods paper-unit,ours-linearized,ours-pose-conformal,ransag-5000,monte-carlo-1000]\n";

struct Command {
  const char* name;
  int (*run)(int, char**);
};
const Command kCommands[] = {
    {"calibrate", cp_cli::run_calibrate},
    {"region", cp_cli::run_region},
    {"calibrate-pose", cp_cli::run_calibrate_pose},
    {"sample", cp_cli::run_sample},
    {"evaluate", cp_cli::run_evaluate},
};

void fail(const std::string& msg) {
  std::string line = msg;
  for (char& c : line)
    if (c == '\n' || c == '\r') c = ' ';
  std::cerr << "conformal-pose: error: " << line << std::endl;
}
}  // namespace

int main(int argc, char** argv) {
  if (argc < 2 || std::strcmp(argv[1], "--help") == 0 || std::strcmp(argv[1], "-h") == 0) {
    std::cerr << kUsage;
    return argc < 2 ? 2 : 0;
  }
  for (const Command& c : kCommands) {
    if (std::strcmp(argv[1], c.name) != 0) continue;
    try {
      return c.run(argc - 1, argv + 1);
    } catch (const cp_cli::CliError& e) {
      fail(e.what());
    } catch (const conformal_pose::invalid_argument& e) {
      fail(e.what());
    } catch (const std::exception& e) {
      fail(std::string("internal error: ") + e.what());
    }
    return 2;
  }
  fail(std::string("unknown command '") + argv[1] + "' (see --help)");
  return 2;
}
