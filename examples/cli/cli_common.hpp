// Shared pieces of the conformal-pose command-line tool: argument parsing, JSON reading with
// field-named errors, and JSON writing of Eigen types. Every failure becomes a CliError, which
// main() turns into exit code 2 and one line on stderr, with nothing on stdout.
#pragma once

#include <cmath>
#include <fstream>
#include <iostream>
#include <iterator>
#include <map>
#include <optional>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <nlohmann/json.hpp>

#include "conformal_pose/calibration/conformal_quantile.hpp"
#include "conformal_pose/keypoints/keypoint_gaussian.hpp"
#include "conformal_pose/pipeline/front_end.hpp"
#include "conformal_pose/scores/nonconformity_scores.hpp"

namespace cp_cli {

using json = nlohmann::json;
using ojson = nlohmann::ordered_json;

/// A failure the user can act on; `what()` names the field or option.
struct CliError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

/// `--name value` options; flags are not used by any subcommand.
class Args {
 public:
  Args(int argc, char** argv, int first, const std::vector<std::string>& allowed) {
    for (int i = first; i < argc; ++i) {
      std::string a = argv[i];
      if (a.rfind("--", 0) != 0) throw CliError("unexpected argument '" + a + "'");
      const std::string name = a.substr(2);
      bool ok = false;
      for (const auto& s : allowed) ok = ok || s == name;
      if (!ok) throw CliError("unknown option --" + name);
      if (i + 1 >= argc) throw CliError("option --" + name + " needs a value");
      if (values_.count(name)) throw CliError("option --" + name + " given twice");
      values_[name] = argv[++i];
    }
  }
  bool has(const std::string& name) const { return values_.count(name) != 0; }
  std::string get(const std::string& name, const std::string& fallback) const {
    auto it = values_.find(name);
    return it == values_.end() ? fallback : it->second;
  }
  std::optional<std::string> maybe(const std::string& name) const {
    auto it = values_.find(name);
    if (it == values_.end()) return std::nullopt;
    return it->second;
  }
  double number(const std::string& name, double fallback) const {
    auto it = values_.find(name);
    return it == values_.end() ? fallback : parse_number(it->second, "--" + name);
  }
  long integer(const std::string& name, long fallback) const {
    auto it = values_.find(name);
    if (it == values_.end()) return fallback;
    std::size_t pos = 0;
    long v = 0;
    try {
      v = std::stol(it->second, &pos);
    } catch (const std::exception&) {
      pos = 0;
    }
    if (pos == 0 || pos != it->second.size()) throw CliError("--" + name + ": not an integer: '" + it->second + "'");
    return v;
  }
  static double parse_number(const std::string& s, const std::string& what) {
    std::size_t pos = 0;
    double v = 0;
    try {
      v = std::stod(s, &pos);
    } catch (const std::exception&) {
      pos = 0;
    }
    if (pos == 0 || pos != s.size() || !std::isfinite(v)) throw CliError(what + ": not a finite number: '" + s + "'");
    return v;
  }
  /// One of `choices`, else an error listing them.
  std::string choice(const std::string& name, const std::string& fallback, const std::vector<std::string>& choices) const {
    const std::string v = get(name, fallback);
    std::string list;
    for (const auto& c : choices) {
      if (c == v) return v;
      list += (list.empty() ? "" : "|") + c;
    }
    throw CliError("--" + name + ": '" + v + "' is not one of " + list);
  }

 private:
  std::map<std::string, std::string> values_;
};

inline json parse_json(const std::string& text, const std::string& what) {
  try {
    return json::parse(text);
  } catch (const json::exception& e) {
    throw CliError(what + ": not valid JSON (" + std::string(e.what()) + ")");
  }
}

inline const json& field(const json& j, const char* key, const std::string& path) {
  if (!j.is_object()) throw CliError(path + ": expected an object");
  auto it = j.find(key);
  if (it == j.end()) throw CliError((path.empty() ? std::string() : path + ".") + key + ": missing");
  return *it;
}
inline std::string join(const std::string& path, const char* key) { return path.empty() ? key : path + "." + key; }
inline std::string index(const std::string& path, std::size_t i) { return path + "[" + std::to_string(i) + "]"; }

inline double number(const json& j, const std::string& path) {
  if (!j.is_number()) throw CliError(path + ": expected a number");
  const double v = j.get<double>();
  if (!std::isfinite(v)) throw CliError(path + ": not finite");
  return v;
}
inline const json& array(const json& j, const std::string& path, std::size_t size = 0) {
  if (!j.is_array()) throw CliError(path + ": expected an array");
  if (size && j.size() != size)
    throw CliError(path + ": expected " + std::to_string(size) + " entries, got " + std::to_string(j.size()));
  return j;
}
template <int R>
Eigen::Matrix<double, R, 1> vec(const json& j, const std::string& path) {
  array(j, path, R);
  Eigen::Matrix<double, R, 1> v;
  for (int i = 0; i < R; ++i) v(i) = number(j[i], index(path, i));
  return v;
}
template <int R, int C>
Eigen::Matrix<double, R, C> mat(const json& j, const std::string& path) {
  array(j, path, R);
  Eigen::Matrix<double, R, C> m;
  for (int r = 0; r < R; ++r) {
    const std::string pr = index(path, r);
    array(j[r], pr, C);
    for (int c = 0; c < C; ++c) m(r, c) = number(j[r][c], index(pr, c));
  }
  return m;
}

/// Runs `f`, turning a library invalid_argument into a CliError prefixed with the field path.
template <class F>
auto at_field(const std::string& path, F&& f) -> decltype(f()) {
  try {
    return f();
  } catch (const conformal_pose::invalid_argument& e) {
    throw CliError(path + ": " + e.what());
  }
}

inline conformal_pose::KeypointGaussian<double> gaussian(const json& j, const std::string& path) {
  const Eigen::Vector2d m = vec<2>(field(j, "mean", path), join(path, "mean"));
  const Eigen::Matrix2d S = mat<2, 2>(field(j, "cov", path), join(path, "cov"));
  return at_field(join(path, "cov"), [&] { return conformal_pose::KeypointGaussian<double>(m, S); });
}

inline conformal_pose::KeypointPrediction<double> predictions(const json& j, const std::string& path) {
  array(j, path);
  if (j.empty()) throw CliError(path + ": empty");
  conformal_pose::KeypointPrediction<double> p;
  for (std::size_t i = 0; i < j.size(); ++i) p.push_back(gaussian(j[i], index(path, i)));
  return p;
}

inline std::vector<Eigen::Vector2d> points2(const json& j, const std::string& path) {
  array(j, path);
  std::vector<Eigen::Vector2d> v;
  for (std::size_t i = 0; i < j.size(); ++i) v.push_back(vec<2>(j[i], index(path, i)));
  return v;
}
inline std::vector<Eigen::Vector3d> points3(const json& j, const std::string& path) {
  array(j, path);
  std::vector<Eigen::Vector3d> v;
  for (std::size_t i = 0; i < j.size(); ++i) v.push_back(vec<3>(j[i], index(path, i)));
  return v;
}

template <class Derived>
ojson to_json(const Eigen::MatrixBase<Derived>& m) {
  ojson out = ojson::array();
  if (m.cols() == 1) {
    for (Eigen::Index i = 0; i < m.rows(); ++i) out.push_back(double(m(i)));
    return out;
  }
  for (Eigen::Index r = 0; r < m.rows(); ++r) {
    ojson row = ojson::array();
    for (Eigen::Index c = 0; c < m.cols(); ++c) row.push_back(double(m(r, c)));
    out.push_back(row);
  }
  return out;
}

/// A double for the output, refusing NaN/inf (a numerical failure must never look like a value).
inline double finite_out(double v, const std::string& what) {
  if (!std::isfinite(v)) throw CliError(what + ": result is not finite");
  return v;
}

inline double epsilon_option(const Args& a) {
  const double eps = a.number("epsilon", 0.1);
  if (!(eps > 0.0 && eps < 1.0)) throw CliError("--epsilon: must lie in (0, 1), got " + a.get("epsilon", ""));
  return eps;
}

/// The --score values: the library's built-in scores (pipeline/front_end.hpp).
inline std::vector<std::string> score_names() { return conformal_pose::type_name_list<conformal_pose::BuiltinScores>(); }

/// Calls f(ScoreTag{}) with the score type named on the command line.
template <class F>
auto with_score(const std::string& name, F&& f) {
  return conformal_pose::with_score(name, "--score", f);
}

inline conformal_pose::QuantileRule rule_option(const Args& a) {
  return conformal_pose::from_string<conformal_pose::QuantileRule>(a.get("rule", "exact"), "--rule");
}

/// The whole of file `path`, which `option` named.
inline std::string read_file(const std::string& path, const std::string& option) {
  std::ifstream f(path);
  if (!f) throw CliError(option + ": cannot open '" + path + "'");
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

/// All of stdin; an error when it holds only whitespace.
inline std::string read_stdin() {
  std::string s((std::istreambuf_iterator<char>(std::cin)), std::istreambuf_iterator<char>());
  if (s.find_first_not_of(" \t\r\n") == std::string::npos) throw CliError("stdin: empty input, expected a JSON object");
  return s;
}

/// A subcommand reads stdin, writes its whole JSON answer to stdout at the end, and throws
/// CliError (or conformal_pose::invalid_argument) on bad input. argv[0] is the subcommand.
/// usage_X() is its synopsis, written from the library's lists of names.
int run_calibrate(int argc, char** argv);
int run_region(int argc, char** argv);
int run_calibrate_pose(int argc, char** argv);
int run_sample(int argc, char** argv);
int run_evaluate(int argc, char** argv);
int run_export_bop(int argc, char** argv);
int run_draw(int argc, char** argv);
std::string usage_calibrate();
std::string usage_region();
std::string usage_calibrate_pose();
std::string usage_sample();
std::string usage_evaluate();
std::string usage_export_bop();
std::string usage_draw();

}  // namespace cp_cli
