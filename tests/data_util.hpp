// The repository's data/ files (data/README.md names their sources) for the tests that read them.
// A file that is not there fails the test with its path: real-data checks never skip.
#pragma once

#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include <catch2/catch.hpp>

namespace cp_test {

/// data/<file> (e.g. "regressions/huber_lm_no_convergence.json"); fails the running test, naming
/// the path, when it is not a readable file.
inline std::string data_path(const std::string& file) {
  const std::string path = std::string(CONFORMAL_POSE_DATA_DIR) + "/" + file;
  if (!std::filesystem::is_regular_file(path)) FAIL("data file not found: " << path << " (see data/README.md)");
  return path;
}

/// The whole text of data/<file>; fails the running test, naming the path, when it cannot be read.
inline std::string read_data(const std::string& file) {
  const std::string path = data_path(file);
  std::ifstream in(path, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  if (!in || ss.str().empty()) FAIL("data file unreadable or empty: " << path);
  return ss.str();
}

}  // namespace cp_test
