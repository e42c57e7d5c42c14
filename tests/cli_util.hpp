// Runs the conformal-pose tool with a given stdin and captures exit code, stdout and stderr.
#pragma once

#include <sys/wait.h>

#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <string>
#include <unistd.h>

#include <catch2/catch.hpp>

namespace cp_test {

struct CliRun {
  int exit_code = -1;
  std::string out, err;
};

inline std::string slurp(const std::string& path) {
  std::ifstream f(path);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

inline CliRun run_cli(const std::string& args, const std::string& input) {
  char dir_template[] = "/tmp/cp_cli_XXXXXX";
  const char* dir = mkdtemp(dir_template);
  REQUIRE(dir != nullptr);
  const std::string d(dir), in = d + "/in.json", out = d + "/out", err = d + "/err";
  std::ofstream(in) << input;
  const std::string cmd = std::string(CONFORMAL_POSE_CLI) + " " + args + " < " + in + " > " + out + " 2> " + err;
  const int status = std::system(cmd.c_str());
  CliRun r;
  r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  r.out = slurp(out);
  r.err = slurp(err);
  std::remove(in.c_str());
  std::remove(out.c_str());
  std::remove(err.c_str());
  rmdir(dir);
  return r;
}

/// The error contract: exit 2, exactly one line on stderr containing `needle`, nothing on stdout.
inline void require_cli_error(const CliRun& r, const std::string& needle) {
  INFO("stderr: " << r.err << " stdout: " << r.out);
  REQUIRE(r.exit_code == 2);
  REQUIRE(r.out.empty());
  REQUIRE(r.err.find(needle) != std::string::npos);
  REQUIRE(r.err.find('\n') == r.err.size() - 1);
}

}  // namespace cp_test
