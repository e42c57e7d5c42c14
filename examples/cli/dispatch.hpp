// The conformal-pose command table and its error contract, shared by main() and the CLI fuzzer
// (fuzz/fuzz_cli.cpp), so that the fuzzer tests exactly what the tool does.
// Any failure: exit code 2, one line "conformal-pose: error: ..." on stderr, nothing on stdout.
#pragma once

#include <cstring>
#include <exception>
#include <iostream>
#include <new>
#include <string>

#include "cli_common.hpp"

namespace cp_cli {

inline const char* usage() {
  return "usage: conformal-pose <command> [options] < input.json > output.json\n"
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
}

/// Writes the one error line (newlines in the message folded into spaces).
inline void fail(const std::string& msg) {
  std::string line = msg;
  for (char& c : line)
    if (c == '\n' || c == '\r') c = ' ';
  std::cerr << "conformal-pose: error: " << line << std::endl;
}

/// argv[1] is the subcommand. Returns the exit code; never throws.
inline int dispatch(int argc, char** argv) {
  struct Command {
    const char* name;
    int (*run)(int, char**);
  };
  static const Command kCommands[] = {
      {"calibrate", run_calibrate}, {"region", run_region},     {"calibrate-pose", run_calibrate_pose},
      {"sample", run_sample},       {"evaluate", run_evaluate},
  };
  if (argc < 2 || std::strcmp(argv[1], "--help") == 0 || std::strcmp(argv[1], "-h") == 0) {
    std::cerr << usage();
    return argc < 2 ? 2 : 0;
  }
  for (const Command& c : kCommands) {
    if (std::strcmp(argv[1], c.name) != 0) continue;
    try {
      return c.run(argc - 1, argv + 1);
    } catch (const CliError& e) {
      fail(e.what());
    } catch (const conformal_pose::invalid_argument& e) {
      fail(e.what());
    } catch (const std::bad_alloc&) {
      fail("out of memory");
    } catch (const std::exception& e) {
      fail(std::string("internal error: ") + e.what());
    }
    return 2;
  }
  fail(std::string("unknown command '") + argv[1] + "' (see --help)");
  return 2;
}

}  // namespace cp_cli
