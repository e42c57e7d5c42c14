/// @file
/// The evaluation's outputs: Markdown tables, results.json (docs/design.md 4) and an all-or-nothing file writer.
#pragma once

#include <cerrno>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <optional>
#include <random>
#include <sstream>
#include <stdexcept>
#include <string>
#include <system_error>
#include <utility>
#include <vector>

#if defined(__unix__) || defined(__APPLE__)
#include <pthread.h>
#include <signal.h>
#include <unistd.h>
#endif

#include <nlohmann/json.hpp>

#include "conformal_pose/evaluation/paper_results.hpp"
#include "methods.hpp"

namespace cp_eval {

using ojson = nlohmann::ordered_json;

/// A number, or null when it is not finite (JSON has no infinity; e.g. a radius with an infinite quantile).
inline ojson finite_or_null(double v) { return std::isfinite(v) ? ojson(v) : ojson(nullptr); }

/// M of docs/design.md 4, keys in the documented order.
inline ojson summary_json(const cp::MethodSummary& s) {
  ojson m;
  m["acc"] = s.acc;
  m["eta_kpt"] = s.eta_kpt;
  m["mean_radius_px"] = finite_or_null(s.mean_radius_px);
  m["eta_R"] = s.eta_R;
  m["eta_t"] = s.eta_t;
  m["eta_R_tangent"] = s.eta_R_tangent;
  m["eta_pose"] = s.eta_pose;
  m["V_R_1e3deg3"] = s.V_R_1e3deg3 ? finite_or_null(*s.V_R_1e3deg3) : ojson(nullptr);
  m["V_t_1e-3m3"] = s.V_t_1em3m3 ? finite_or_null(*s.V_t_1em3m3) : ojson(nullptr);
  m["out_R"] = s.out_R;
  m["out_t"] = s.out_t;
  m["instances"] = s.instances;
  m["us_per_instance"] = s.us_per_instance;
  return m;
}

/// The seed paper's figures for its own method that a result compares with: on the LM-O replica one
/// per object (by name), on the SPEED replica the paper's one row against the mean over folds
/// (`split` = -1 for the mean); none for a BOP dataset or when paper-unit did not run.
struct PaperComparison {
  std::string label;
  long split = -1;
  const ev::PaperResult* paper = nullptr;
};

inline std::vector<PaperComparison> paper_comparisons(const EvaluationResult& r) {
  std::vector<PaperComparison> out;
  if (!r.simulated || std::find(r.methods.begin(), r.methods.end(), Method::PaperUnit) == r.methods.end()) return out;
  if (r.dataset == "lmo") {
    for (std::size_t s = 0; s < r.splits.size(); ++s)
      for (const ev::PaperResult& p : ev::kPaperUnitLmo)
        if (r.splits[s].name == p.name) out.push_back({p.name, static_cast<long>(s), &p});
    if (out.size() == std::size(ev::kPaperUnitLmo)) out.push_back({"**mean**", -1, &ev::kPaperUnitLmoMean});
  } else if (r.dataset == "speed") {
    out.push_back({"tango (mean over folds)", -1, &ev::kPaperUnitSpeed});
  }
  return out;
}

/// The paper's figures as results.json's "paper" entry: {"method","per_object":{OBJ:P},"mean":P};
/// `comparisons` is paper_comparisons(r).
inline ojson paper_json(const EvaluationResult& r, const std::vector<PaperComparison>& comparisons) {
  const auto one = [](const ev::PaperResult& p) {
    ojson e;
    e["object_id"] = p.object_id;
    e["acc"] = p.acc_pct / 100.0;
    e["eta_t"] = p.eta_t_pct / 100.0;
    e["eta_R"] = p.eta_R_pct / 100.0;
    e["V_t_1e-3m3"] = p.V_t_1em3m3;
    e["out_t"] = p.out_t;
    e["V_R_1e3deg3"] = p.V_R_1e3deg3;
    e["out_R"] = p.out_R;
    return e;
  };
  ojson j;
  j["method"] = method_name(Method::PaperUnit);
  ojson per = ojson::object();
  ojson mean;
  for (const PaperComparison& c : comparisons) {
    if (c.split >= 0) per[r.splits[std::size_t(c.split)].name] = one(*c.paper);
    else mean = one(*c.paper);
  }
  j["per_object"] = per;
  j["mean"] = mean;
  return j;
}

/// {"dataset","epsilon","seed","simulated_detector","symmetry","methods":{NAME:{"mean":M,"per_object":{OBJ:M}}},
///  "paper" (a replica with paper-unit only)}
inline ojson results_json(const EvaluationResult& r) {
  ojson j;
  j["dataset"] = r.dataset;
  j["epsilon"] = r.epsilon;
  j["seed"] = r.seed;
  j["simulated_detector"] = r.simulated;
  j["symmetry"] = symmetry_handling_name(r.symmetry);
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
  if (const std::vector<PaperComparison> paper = paper_comparisons(r); !paper.empty()) j["paper"] = paper_json(r, paper);
  return j;
}

namespace impl {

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
         " | Acc % | eta_kpt % | radius px | eta_R % | eta_t % | eta_R tangent % | eta_pose % | V_R 1e3 deg^3 | Out_R | "
         "V_t 1e-3 m^3 | Out_t | N | us/inst |\n"
         "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n";
}

inline std::string row(const std::string& label, const cp::MethodSummary& s) {
  std::ostringstream o;
  o << "| " << label << " | " << pct(s.acc) << " | " << pct(s.eta_kpt) << " | " << fixed(s.mean_radius_px, 2) << " | "
    << pct(s.eta_R) << " | " << pct(s.eta_t) << " | " << pct(s.eta_R_tangent) << " | " << pct(s.eta_pose) << " | "
    << sig(s.V_R_1e3deg3) << " | "
    << s.out_R << " | " << sig(s.V_t_1em3m3) << " | " << s.out_t << " | " << s.instances << " | "
    << fixed(s.us_per_instance, 1) << " |\n";
  return o.str();
}

inline std::string dataset_title(const std::string& d) { return d == "lmo" ? "LM-O" : d == "speed" ? "SPEED" : d; }

}  // namespace impl

/// The Markdown report: heading (simulated detector, its parameters, the seed), the mean table, then
/// one per-split table per method (objects for LM-O, folds for SPEED).
inline std::string markdown_report(const EvaluationResult& r) {
  std::ostringstream o;
  const std::string title = impl::dataset_title(r.dataset);
  std::size_t cal = 0, test = 0;
  for (const auto& s : r.splits) {
    cal += s.calibration_images;
    test += s.test_images;
  }
  const bool folds = r.dataset == "speed";
  if (r.simulated)
    o << "## " << title << " replica, eps = " << r.epsilon << ": SIMULATED detector (real geometry and camera, "
      << "no real images, no trained network), seed " << r.seed << "\n\n";
  else
    o << "## " << title << ", eps = " << r.epsilon << ": " << r.source << "\n\n";
  o << r.splits.size() << (folds ? " folds" : " objects") << ", " << cal << " calibration and " << test
    << " test instances in total; every method on the same test instances. Mean row = unweighted mean over "
    << (folds ? "folds" : "objects") << " (Out and N: sums). eta_R: Euler ZYX (the paper's); "
    << "eta_R tangent: Log(R_gt R_hat^T) chart; eta_pose: rotation (tangent) AND translation covered (the 6-D "
    << "ellipsoid for ours-joint). A region over tau (90^3 deg^3, 1 m^3) is Out: not covering, not in V.\n\n";
  std::string symmetric;
  for (const auto& s : r.splits)
    if (s.symmetries > 1) symmetric += (symmetric.empty() ? "" : ", ") + s.name + " (" + std::to_string(s.symmetries) + ")";
  o << "Symmetry handling: " << symmetry_handling_name(r.symmetry);
  if (r.symmetry == SymmetryHandling::ExceptPaper)
    o << " (paper-unit is evaluated as the paper evaluates it, against the annotated pose alone)";
  if (r.symmetry != SymmetryHandling::Off && !symmetric.empty())
    o << "; for " << symmetric << " (group sizes) every score, coverage event and Acc of "
      << (r.symmetry == SymmetryHandling::On ? "every method" : "the other methods")
      << " takes the nearest symmetric equivalent of the annotated pose";
  o << ".\n\n";
  if (r.simulated) o << "Simulated detector (DetectorModel):\n\n```\n" << r.detector.describe() << "```\n\n";
  o << "### Mean over " << (folds ? "folds" : "objects") << "\n\n" << impl::header("method");
  for (Method m : r.methods) o << impl::row(method_name(m), r.mean(m));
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
    o << "### " << method_name(m) << " per " << (folds ? "fold" : "object") << "\n\n"
      << impl::header(folds ? "fold" : "object");
    for (std::size_t s = 0; s < r.splits.size(); ++s) o << impl::row(r.splits[s].name, r.summary(s, m));
    o << impl::row("**mean**", r.mean(m)) << '\n';
  }
  const std::vector<PaperComparison> paper = paper_comparisons(r);
  if (!paper.empty()) {
    o << "### paper-unit against the paper's own results (real detections; Tables 3 and 4 of Wang et al. 2025)\n\n"
      << "The simulated detector is fitted to the paper's figures for this one method and rule at eps = 0.1 "
      << "(tools/fit-replica.py): per object eta_t and eta_R, and the means of Acc, V_t and V_R. Every other "
      << "figure here, and every other method's, is a prediction on the same simulated data. Symmetry "
      << "handling for paper-unit: "
      << (uses_symmetry(Method::PaperUnit, r.symmetry) ? "on (the paper has none)" : "off, as in the paper")
      << ".\n\n"
      << "| object | Acc % | paper | eta_t % | paper | eta_R % | paper | V_t 1e-3 m^3 | paper | V_R 1e3 deg^3 | paper | "
         "Out_R | paper |\n"
      << "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n";
    for (const PaperComparison& c : paper) {
      const cp::MethodSummary s = c.split >= 0 ? r.summary(std::size_t(c.split), Method::PaperUnit) : r.mean(Method::PaperUnit);
      std::size_t out_R = s.out_R;
      if (c.split < 0 && !r.splits.empty()) out_R = (s.out_R + r.splits.size() / 2) / r.splits.size();  // the mean count
      o << "| " << c.label << " | " << impl::pct(s.acc) << " | " << impl::fixed(c.paper->acc_pct, 2) << " | "
        << impl::pct(s.eta_t) << " | " << impl::fixed(c.paper->eta_t_pct, 2) << " | "
        << impl::pct(s.eta_R) << " | " << impl::fixed(c.paper->eta_R_pct, 2) << " | " << impl::sig(s.V_t_1em3m3) << " | "
        << impl::sig(c.paper->V_t_1em3m3) << " | " << impl::sig(s.V_R_1e3deg3) << " | "
        << impl::sig(c.paper->V_R_1e3deg3) << " | " << out_R << " | " << c.paper->out_R << " |\n";
    }
    o << "\nOut_R of the mean row: the mean count per " << (folds ? "fold" : "object") << ".\n\n";
  }
  return o.str();
}

/// The symmetric splits of `on` (symmetry handling on for every method) next to the same splits and
/// methods of `off` (handling off), both evaluated on those splits alone: what coverage falls to, and why.
inline std::string symmetry_comparison(const EvaluationResult& on, const EvaluationResult& off) {
  std::ostringstream o;
  o << "### Symmetric objects: symmetry handling on and off\n\n"
    << "Off, every score and coverage event uses the annotated pose alone, as the paper and the sampling "
    << "baseline do, while the detector predicts a symmetric equivalent in part of the images. Conformal "
    << "calibration still reaches its keypoint level, but only by widening the regions to the flip distance; "
    << "the pose regions then pass the volume threshold and count as Out (not covering).\n\n"
    << impl::header("object, method, symmetry");
  for (std::size_t s = 0; s < off.splits.size(); ++s) {
    std::size_t k = 0;
    while (k < on.splits.size() && on.splits[k].name != off.splits[s].name) ++k;
    if (k == on.splits.size()) continue;
    for (Method m : off.methods) {
      const std::string label = off.splits[s].name + ", " + method_name(m);
      o << impl::row(label + ", on", on.summary(k, m)) << impl::row(label + ", off", off.summary(s, m));
    }
  }
  o << '\n';
  return o.str();
}

/// @name All-or-nothing output files
///
/// `write_files_atomically(files)` either puts every (path, content) in place or leaves the
/// destinations exactly as they were (byte for byte, old files restored), with no temporary or
/// backup left behind, and then throws std::runtime_error naming the failure:
///
///  1. Check: the destinations are distinct, each parent is an existing directory and each
///     destination is absent or a regular file (a directory, a symbolic link, a FIFO... in its place
///     is an error before anything is written). Fresh sibling names `<name>.tmp-<token>` and
///     `<name>.bak-<token>`, which no file has, are chosen for the whole batch.
///  2. Write every content to its temporary (exclusive create, flushed and fsync'ed).
///  3. Commit, file by file: back the old file up as a hard link `<name>.bak-<token>` (where the file
///     system has no hard links: renamed there), then rename the temporary over the destination. A
///     rename replaces atomically, so with hard links a reader always sees either the old or the new
///     file under each name.
///  4. Success: remove the backups. Failure at any step: undo the commit in reverse (rename each
///     backup back over its destination, remove destinations that did not exist before), then remove
///     every temporary and backup.
///
/// While it runs, SIGINT, SIGTERM, SIGHUP and SIGQUIT are blocked (POSIX), so that Ctrl-C cannot stop
/// it between two renames; a signal that arrives is delivered when it returns or throws, i.e. after
/// the commit or the rollback.
///
/// What is still not covered, honestly:
///  - a crash of the process (SIGKILL, abort, power loss) in step 3: a prefix of the files is new,
///    the rest old, and the `.tmp-`/`.bak-` names left in the directory tell which (each `.bak-` holds
///    an old file). The temporaries are fsync'ed, so a new file is never truncated; the directory is
///    not, so after a power loss some renames may be lost.
///  - a rollback step that itself fails (the directory made read-only meanwhile, an I/O error): the
///    error message then says which file could not be restored and which backup still holds its old
///    content, and that backup is kept.
///  - after a successful commit, a backup that cannot be removed stays (the new files are in place).
///  - another process writing the same directory at the same time: there is no lock.
///
/// Test hook (not for users): the environment variable `CONFORMAL_POSE_TEST_FAIL_WRITE_STEP=K`,
/// read by this writer only, forces a failure at its K-th step, counting from 1: the temporary writes
/// of step 2 (one per file, in order; the forced failure comes after half the content was written),
/// then in step 3 for each file in order its backup (only where an old file exists) and its final
/// rename. With n files of which b exist, there are 2n + b steps; K = 0, K > 2n + b or a value that is
/// not a decimal integer forces nothing. tests/test_cli_evaluate.cpp fails every step in turn.
/// @{

/// Throws std::runtime_error unless every path can take a new file (step 1 above).
inline void check_destinations(const std::vector<std::filesystem::path>& paths) {
  namespace fs = std::filesystem;
  std::vector<fs::path> seen;
  for (const fs::path& p : paths) {
    if (p.filename().empty()) throw std::runtime_error("'" + p.string() + "' does not name a file");
    std::error_code ec;
    fs::path key = fs::absolute(p, ec).lexically_normal();
    if (ec) key = p.lexically_normal();
    for (const fs::path& q : seen)
      if (q == key) throw std::runtime_error("'" + p.string() + "' is given twice");
    seen.push_back(key);
    const fs::path dir = p.has_parent_path() ? p.parent_path() : fs::path(".");
    if (!fs::is_directory(dir, ec)) throw std::runtime_error("'" + dir.string() + "' is not a directory");
    const fs::file_status st = fs::symlink_status(p, ec);
    if (ec && st.type() != fs::file_type::not_found)
      throw std::runtime_error("cannot inspect '" + p.string() + "': " + ec.message());
    if (st.type() != fs::file_type::not_found && st.type() != fs::file_type::regular)
      throw std::runtime_error("'" + p.string() + "' exists and is not a regular file (" +
                               (st.type() == fs::file_type::directory ? "a directory"
                                : st.type() == fs::file_type::symlink ? "a symbolic link"
                                                                      : "a special file") +
                               "); nothing was written");
  }
}

namespace impl {

/// The test hook's step counter (see above).
class WriteSteps {
 public:
  WriteSteps() {
    const char* v = std::getenv("CONFORMAL_POSE_TEST_FAIL_WRITE_STEP");
    if (!v || !*v) return;
    unsigned long long k = 0;
    for (const char* c = v; *c; ++c) {
      if (*c < '0' || *c > '9' || k > 1000000000ull) return;
      k = 10 * k + static_cast<unsigned long long>(*c - '0');
    }
    fail_at_ = k;
  }
  /// Counts one step; true when the hook asks this one to fail.
  bool next() { return ++done_ == fail_at_; }
  std::string injected(const std::string& what) const {
    return what + ": failure injected at write step " + std::to_string(done_) +
           " (test hook CONFORMAL_POSE_TEST_FAIL_WRITE_STEP)";
  }

 private:
  unsigned long long fail_at_ = 0, done_ = 0;
};

/// Blocks the terminating signals a user sends for the lifetime of the object (POSIX; a no-op elsewhere).
class BlockInterrupts {
 public:
#if defined(__unix__) || defined(__APPLE__)
  BlockInterrupts() {
    sigset_t s;
    sigemptyset(&s);
    for (int sig : {SIGINT, SIGTERM, SIGHUP, SIGQUIT}) sigaddset(&s, sig);
    active_ = pthread_sigmask(SIG_BLOCK, &s, &old_) == 0;
  }
  ~BlockInterrupts() {
    if (active_) pthread_sigmask(SIG_SETMASK, &old_, nullptr);
  }

 private:
  sigset_t old_{};
  bool active_ = false;
#endif
 public:
  BlockInterrupts(const BlockInterrupts&) = delete;
  BlockInterrupts& operator=(const BlockInterrupts&) = delete;
};

/// A suffix that no `<destination>.tmp-X` / `.bak-X` has yet.
inline std::string unused_token(const std::vector<std::filesystem::path>& dests) {
  std::random_device rd;
  for (int attempt = 0; attempt < 64; ++attempt) {
    char b[32];
    std::snprintf(b, sizeof b, "%08x%08x", static_cast<unsigned>(rd()), static_cast<unsigned>(rd()));
    bool free = true;
    for (const auto& d : dests)
      for (const char* kind : {".tmp-", ".bak-"}) {
        std::error_code ec;
        free = free && std::filesystem::symlink_status(d.string() + kind + b, ec).type() ==
                           std::filesystem::file_type::not_found;
      }
    if (free) return b;
  }
  throw std::runtime_error("cannot find an unused temporary file name next to '" + dests.front().string() + "'");
}

inline std::string errno_text(int e) { return e ? std::string(": ") + std::strerror(e) : std::string(); }

/// Creates `path` (it must not exist), writes `content`, flushes it to disk. `created` turns true as
/// soon as the file exists, so that the caller removes it whatever happens next.
inline void write_new_file(const std::filesystem::path& path, const std::string& content, bool& created,
                           WriteSteps& steps) {
  const std::string what = "cannot write '" + path.string() + "'";
  errno = 0;
  std::FILE* f = std::fopen(path.string().c_str(), "wbx");  // C11 "x": exclusive create, never an existing file
  if (!f) throw std::runtime_error(what + errno_text(errno));
  created = true;
  const bool inject = steps.next();
  const std::size_t n = inject ? content.size() / 2 : content.size();
  errno = 0;
  bool ok = std::fwrite(content.data(), 1, n, f) == n && std::fflush(f) == 0;
#if defined(__unix__) || defined(__APPLE__)
  ok = ok && ::fsync(::fileno(f)) == 0;
#endif
  const int e = errno;
  ok = std::fclose(f) == 0 && ok;
  if (inject) throw std::runtime_error(steps.injected(what));
  if (!ok) throw std::runtime_error(what + errno_text(e));
}

}  // namespace impl

/// Writes every (path, content) all or nothing (see above); throws std::runtime_error on failure,
/// with the destinations as they were before the call.
inline void write_files_atomically(const std::vector<std::pair<std::filesystem::path, std::string>>& files) {
  namespace fs = std::filesystem;
  if (files.empty()) return;
  std::vector<fs::path> dests;
  for (const auto& f : files) dests.push_back(f.first);
  check_destinations(dests);

  struct Entry {
    fs::path dest, tmp, bak;
    bool had_old = false;     // a regular file was at dest when we started
    bool tmp_exists = false;  // we created tmp and it is still there
    bool bak_exists = false;  // we created bak and it is still there
    bool moved_away = false;  // the backup was a rename: dest is gone until installed or restored
    bool installed = false;   // tmp was renamed over dest
  };
  const impl::BlockInterrupts no_interrupts;
  impl::WriteSteps steps;
  const std::string token = impl::unused_token(dests);
  std::vector<Entry> e(files.size());
  for (std::size_t i = 0; i < files.size(); ++i) {
    e[i].dest = dests[i];
    e[i].tmp = dests[i].string() + ".tmp-" + token;
    e[i].bak = dests[i].string() + ".bak-" + token;
    std::error_code ec;
    e[i].had_old = fs::symlink_status(dests[i], ec).type() == fs::file_type::regular;
  }

  try {
    for (std::size_t i = 0; i < files.size(); ++i)
      impl::write_new_file(e[i].tmp, files[i].second, e[i].tmp_exists, steps);
    for (Entry& x : e) {
      if (x.had_old) {
        if (steps.next()) throw std::runtime_error(steps.injected("cannot back up '" + x.dest.string() + "'"));
        std::error_code ec;
        fs::create_hard_link(x.dest, x.bak, ec);
        if (ec) {  // no hard links here (FAT, some network file systems): move the old file aside instead
          std::error_code ec2;
          if (fs::symlink_status(x.bak, ec2).type() != fs::file_type::not_found)
            throw std::runtime_error("cannot back up '" + x.dest.string() + "': '" + x.bak.string() + "' appeared");
          fs::rename(x.dest, x.bak, ec2);
          if (ec2) throw std::runtime_error("cannot back up '" + x.dest.string() + "': " + ec2.message());
          x.moved_away = true;
        }
        x.bak_exists = true;
      }
      if (steps.next()) throw std::runtime_error(steps.injected("cannot replace '" + x.dest.string() + "'"));
      std::error_code ec;
      fs::rename(x.tmp, x.dest, ec);
      if (ec) throw std::runtime_error("cannot replace '" + x.dest.string() + "': " + ec.message());
      x.tmp_exists = false;
      x.installed = true;
    }
  } catch (const std::exception& failure) {
    // Roll back in reverse; nothing here throws but bad_alloc.
    std::string unrestored;
    for (auto it = e.rbegin(); it != e.rend(); ++it) {
      Entry& x = *it;
      std::error_code ec;
      if (x.bak_exists && (x.installed || x.moved_away)) {
        fs::rename(x.bak, x.dest, ec);  // the old file back under its name (bak and dest are distinct inodes)
        if (!ec) x.bak_exists = false;
      } else if (x.installed) {
        fs::remove(x.dest, ec);  // there was no file before
      }
      if (ec && x.bak_exists)
        unrestored += "; ROLLBACK FAILED: could not restore '" + x.dest.string() + "' (" + ec.message() +
                      "), its old content is kept in '" + x.bak.string() + "'";
      else if (ec)
        unrestored += "; ROLLBACK FAILED: could not remove the new '" + x.dest.string() + "' (" + ec.message() + ")";
    }
    for (Entry& x : e) {
      std::error_code ec;
      if (x.tmp_exists) fs::remove(x.tmp, ec);
      if (x.bak_exists && !(x.installed || x.moved_away)) fs::remove(x.bak, ec);  // a hard link: dest still holds it
    }
    throw std::runtime_error(failure.what() + (unrestored.empty() ? std::string("; no file was changed") : unrestored));
  }
  for (Entry& x : e) {
    std::error_code ec;
    if (x.bak_exists) fs::remove(x.bak, ec);  // best effort: the new files are in place either way
  }
}

/// @}

}  // namespace cp_eval
