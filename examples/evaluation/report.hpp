/// @file
/// The evaluation's outputs: Markdown tables, results.json (design.md 4) and an all-or-nothing file writer.
#pragma once

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <optional>
#include <sstream>
#include <stdexcept>
#include <string>
#include <system_error>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include "methods.hpp"

namespace cp_eval {

using ojson = nlohmann::ordered_json;

/// A number, or null when it is not finite (JSON has no infinity; e.g. a radius with an infinite quantile).
inline ojson finite_or_null(double v) { return std::isfinite(v) ? ojson(v) : ojson(nullptr); }

/// M of design.md 4, keys in the documented order.
inline ojson summary_json(const cp::MethodSummary& s) {
  ojson m;
  m["acc"] = s.acc;
  m["eta_kpt"] = s.eta_kpt;
  m["mean_radius_px"] = finite_or_null(s.mean_radius_px);
  m["eta_R"] = s.eta_R;
  m["eta_t"] = s.eta_t;
  m["eta_R_tangent"] = s.eta_R_tangent;
  m["V_R_1e3deg3"] = s.V_R_1e3deg3 ? finite_or_null(*s.V_R_1e3deg3) : ojson(nullptr);
  m["V_t_1e-3m3"] = s.V_t_1em3m3 ? finite_or_null(*s.V_t_1em3m3) : ojson(nullptr);
  m["out_R"] = s.out_R;
  m["out_t"] = s.out_t;
  m["instances"] = s.instances;
  m["us_per_instance"] = s.us_per_instance;
  return m;
}

/// {"dataset","epsilon","seed","simulated_detector":true,"methods":{NAME:{"mean":M,"per_object":{OBJ:M}}}}
inline ojson results_json(const EvaluationResult& r) {
  ojson j;
  j["dataset"] = r.dataset;
  j["epsilon"] = r.epsilon;
  j["seed"] = r.seed;
  j["simulated_detector"] = true;
  ojson methods = ojson::object();
  for (Method m : r.methods) {
    ojson e;
    e["mean"] = summary_json(r.mean(m));
    ojson per = ojson::object();
    for (std::size_t s = 0; s < r.splits.size(); ++s) per[r.splits[s].name] = summary_json(r.summary(s, m));
    e["per_object"] = per;
    methods[method_name(m)] = e;
  }
  j["methods"] = methods;
  return j;
}

namespace detail {

inline std::string fixed(double v, int digits) {
  if (!std::isfinite(v)) return "inf";
  char b[64];
  std::snprintf(b, sizeof b, "%.*f", digits, v);
  return b;
}
inline std::string sig(const std::optional<double>& v) {
  if (!v) return "N/A";
  if (!std::isfinite(*v)) return "inf";
  char b[64];
  std::snprintf(b, sizeof b, "%.4g", *v);
  return b;
}
inline std::string pct(double share) { return fixed(100.0 * share, 2); }

inline std::string header(const std::string& first) {
  return "| " + first +
         " | Acc % | eta_kpt % | radius px | eta_R % | eta_t % | eta_R tangent % | V_R 1e3 deg^3 | Out_R | "
         "V_t 1e-3 m^3 | Out_t | N | us/inst |\n"
         "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n";
}

inline std::string row(const std::string& label, const cp::MethodSummary& s) {
  std::ostringstream o;
  o << "| " << label << " | " << pct(s.acc) << " | " << pct(s.eta_kpt) << " | " << fixed(s.mean_radius_px, 2) << " | "
    << pct(s.eta_R) << " | " << pct(s.eta_t) << " | " << pct(s.eta_R_tangent) << " | " << sig(s.V_R_1e3deg3) << " | "
    << s.out_R << " | " << sig(s.V_t_1em3m3) << " | " << s.out_t << " | " << s.instances << " | "
    << fixed(s.us_per_instance, 1) << " |\n";
  return o.str();
}

inline std::string dataset_title(const std::string& d) { return d == "lmo" ? "LM-O" : d == "speed" ? "SPEED" : d; }

}  // namespace detail

/// The Markdown report: heading (simulated detector, its parameters, the seed), the mean table, then
/// one per-split table per method (objects for LM-O, folds for SPEED).
inline std::string markdown_report(const EvaluationResult& r) {
  std::ostringstream o;
  const std::string title = detail::dataset_title(r.dataset);
  std::size_t cal = 0, test = 0;
  for (const auto& s : r.splits) {
    cal += s.calibration_images;
    test += s.test_images;
  }
  o << "## " << title << " replica, eps = " << r.epsilon << ": SIMULATED detector (real geometry and camera, "
    << "no real images, no trained network), seed " << r.seed << "\n\n"
    << r.splits.size() << (r.dataset == "lmo" ? " objects" : " folds") << ", " << cal << " calibration and " << test
    << " test images in total; every method on the same test instances. Mean row = unweighted mean over "
    << (r.dataset == "lmo" ? "objects" : "folds") << " (Out and N: sums). eta_R: Euler ZYX (the paper's); "
    << "eta_R tangent: Log(R_gt R_hat^T) chart. A region over tau (90^3 deg^3, 1 m^3) is Out: not covering, not in V.\n\n"
    << "Simulated detector (DetectorModel):\n\n```\n"
    << r.detector.describe() << "```\n\n";
  o << "### Mean over " << (r.dataset == "lmo" ? "objects" : "folds") << "\n\n" << detail::header("method");
  for (Method m : r.methods) o << detail::row(method_name(m), r.mean(m));
  o << '\n';
  bool any_failure = false;
  for (Method m : r.methods) {
    std::size_t f = 0;
    for (std::size_t s = 0; s < r.splits.size(); ++s) f += r.at(s, m).failures;
    if (f) {
      if (!any_failure) o << "Instances without any pose region (counted Out, not accurate):";
      o << ' ' << method_name(m) << ' ' << f << ';';
      any_failure = true;
    }
  }
  if (any_failure) o << "\n\n";
  o << "Notes: paper-unit = the paper's Unit rule (c = 1), a first-order error ellipsoid, not a coverage claim; "
    << "monte-carlo-1000 = sample covariance of 1000 re-solves from the predicted Gaussians at scale 1, likewise "
    << "no coverage claim (its keypoint columns are the 1-sigma ellipses it samples from); ransag-5000 = convex "
    << "hulls of RANSAG's samples over the paper-unit balls.\n\n";
  for (Method m : r.methods) {
    o << "### " << method_name(m) << " per " << (r.dataset == "lmo" ? "object" : "fold") << "\n\n"
      << detail::header(r.dataset == "lmo" ? "object" : "fold");
    for (std::size_t s = 0; s < r.splits.size(); ++s) o << detail::row(r.splits[s].name, r.summary(s, m));
    o << detail::row("**mean**", r.mean(m)) << '\n';
  }
  return o.str();
}

/// Writes every (path, content) to a temporary sibling first and renames them only when all were
/// written: a failure leaves no half-written output (at worst some complete older files).
inline void write_files_atomically(const std::vector<std::pair<std::filesystem::path, std::string>>& files) {
  std::vector<std::filesystem::path> temps;
  const auto cleanup = [&] {
    std::error_code ec;
    for (const auto& t : temps) std::filesystem::remove(t, ec);
  };
  try {
    for (const auto& f : files) {
      std::filesystem::path tmp = f.first;
      tmp += ".tmp";
      temps.push_back(tmp);
      std::ofstream os(tmp, std::ios::binary | std::ios::trunc);
      if (!os) throw std::runtime_error("cannot write '" + tmp.string() + "'");
      os << f.second;
      os.close();
      if (!os) throw std::runtime_error("cannot write '" + tmp.string() + "'");
    }
    for (std::size_t i = 0; i < files.size(); ++i) std::filesystem::rename(temps[i], files[i].first);
  } catch (...) {
    cleanup();
    throw;
  }
}

}  // namespace cp_eval
