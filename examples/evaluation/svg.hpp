/// @file
/// Hand-written SVG figures of the evaluation (no plotting library): volume CDFs, volume box plots, coverage vs eps.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <sstream>
#include <string>
#include <vector>

#include "conformal_pose/visualization/instance_svg.hpp"
#include "methods.hpp"

namespace cp_eval {
namespace svg {

/// Distinguishable colours (Okabe & Ito 2008 palette, then greys).
inline const char* color(std::size_t i) {
  static const char* c[] = {"#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#F0E442", "#000000",
                            "#777777", "#AAAAAA"};
  return c[i % (sizeof(c) / sizeof(c[0]))];
}

inline std::string esc(const std::string& s) { return conformal_pose::xml_escape(s); }

inline std::string num(double v) {
  char b[32];
  std::snprintf(b, sizeof b, "%.2f", v);
  return b;
}

/// What the figures' titles call the data: a replica's simulated detector, or real predictions.
inline std::string data_label(const std::string& dataset, bool simulated) {
  return dataset + (simulated ? " replica (SIMULATED detector)" : " (BOP dataset, the user's predictions)");
}

/// An SVG document built by appending elements.
class Document {
 public:
  Document(double width, double height) : w_(width), h_(height) {}
  void line(double x0, double y0, double x1, double y1, const std::string& stroke, double width = 1.0,
            const std::string& dash = "") {
    os_ << "<line x1=\"" << num(x0) << "\" y1=\"" << num(y0) << "\" x2=\"" << num(x1) << "\" y2=\"" << num(y1)
        << "\" stroke=\"" << stroke << "\" stroke-width=\"" << num(width) << "\"" << dash_attr(dash) << "/>\n";
  }
  void polyline(const std::vector<std::pair<double, double>>& pts, const std::string& stroke, double width = 1.5,
                const std::string& dash = "") {
    if (pts.size() < 2) return;
    os_ << "<polyline fill=\"none\" stroke=\"" << stroke << "\" stroke-width=\"" << num(width) << "\"" << dash_attr(dash)
        << " points=\"";
    for (const auto& p : pts) os_ << num(p.first) << ',' << num(p.second) << ' ';
    os_ << "\"/>\n";
  }
  void rect(double x, double y, double w, double h, const std::string& fill, const std::string& stroke) {
    os_ << "<rect x=\"" << num(x) << "\" y=\"" << num(y) << "\" width=\"" << num(w) << "\" height=\"" << num(h)
        << "\" fill=\"" << fill << "\" stroke=\"" << stroke << "\"/>\n";
  }
  void circle(double x, double y, double r, const std::string& fill) {
    os_ << "<circle cx=\"" << num(x) << "\" cy=\"" << num(y) << "\" r=\"" << num(r) << "\" fill=\"" << fill << "\"/>\n";
  }
  /// anchor: start|middle|end.
  void text(double x, double y, const std::string& s, double size = 11.0, const std::string& anchor = "start",
            double rotate = 0.0) {
    os_ << "<text x=\"" << num(x) << "\" y=\"" << num(y) << "\" font-size=\"" << num(size)
        << "\" font-family=\"sans-serif\" text-anchor=\"" << anchor << "\"";
    if (rotate != 0.0) os_ << " transform=\"rotate(" << num(rotate) << ' ' << num(x) << ' ' << num(y) << ")\"";
    os_ << '>' << esc(s) << "</text>\n";
  }
  std::string str() const {
    std::ostringstream o;
    o << "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n"
      << "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"" << num(w_) << "\" height=\"" << num(h_)
      << "\" viewBox=\"0 0 " << num(w_) << ' ' << num(h_) << "\">\n"
      << "<rect x=\"0\" y=\"0\" width=\"" << num(w_) << "\" height=\"" << num(h_) << "\" fill=\"white\"/>\n"
      << os_.str() << "</svg>\n";
    return o.str();
  }

 private:
  static std::string dash_attr(const std::string& d) { return d.empty() ? "" : " stroke-dasharray=\"" + d + "\""; }
  double w_, h_;
  std::ostringstream os_;
};

/// A tick value without "-0" and without the accumulated rounding of v += step.
inline double tick(double v) {
  const double r = std::round(v * 1e6) / 1e6;
  return r == 0.0 ? 0.0 : r;
}

/// A plot area at (x, y, w, h) in the document with linear data ranges (log axes take log10 data).
struct Panel {
  double x = 0, y = 0, w = 100, h = 100;
  double x0 = 0, x1 = 1, y0 = 0, y1 = 1;
  double px(double v) const { return x + (v - x0) / (x1 - x0) * w; }
  double py(double v) const { return y + h - (v - y0) / (y1 - y0) * h; }
  bool in_x(double v) const { return v >= x0 - 1e-12 && v <= x1 + 1e-12; }

  /// Frame, ticks and labels. Log axes label ticks as 10^k.
  void axes(Document& d, const std::string& xlabel, const std::string& ylabel, bool xlog, double xstep, double ystep,
            const std::string& title) const {
    d.rect(x, y, w, h, "none", "#333333");
    for (double v = std::ceil(x0 / xstep - 1e-9) * xstep; v <= x1 + 1e-9; v += xstep) {
      d.line(px(v), y + h, px(v), y + h + 4, "#333333");
      d.line(px(v), y, px(v), y + h, "#EEEEEE", 0.8);
      std::ostringstream s;
      if (xlog) s << "1e" << static_cast<int>(std::lround(v));
      else s << tick(v);
      d.text(px(v), y + h + 16, s.str(), 10, "middle");
    }
    for (double v = std::ceil(y0 / ystep - 1e-9) * ystep; v <= y1 + 1e-9; v += ystep) {
      d.line(x - 4, py(v), x, py(v), "#333333");
      d.line(x, py(v), x + w, py(v), "#EEEEEE", 0.8);
      std::ostringstream s;
      s << tick(v);
      d.text(x - 6, py(v) + 3.5, s.str(), 10, "end");
    }
    d.text(x + w / 2, y + h + 32, xlabel, 11, "middle");
    d.text(x - 38, y + h / 2, ylabel, 11, "middle", -90);
    d.text(x + w / 2, y - 8, title, 12, "middle");
  }
};

inline std::pair<double, double> finite_log_range(const std::vector<double>& v) {
  double lo = std::numeric_limits<double>::infinity(), hi = -lo;
  for (double x : v)
    if (std::isfinite(x) && x > 0.0) {
      lo = std::min(lo, std::log10(x));
      hi = std::max(hi, std::log10(x));
    }
  return {lo, hi};
}

/// Empirical CDF of V_R (deg^3, log axis), one panel per method, one curve per split; Out and
/// failed regions sit at +infinity, so a curve stops below 1 by their share. Dashed: tau_R.
inline std::string cdf_rotation_volume(const EvaluationResult& r) {
  const std::size_t P = r.methods.size();
  const std::size_t cols = std::min<std::size_t>(P, 3), rows = (P + cols - 1) / cols;
  const double pw = 300, ph = 220, mx = 70, my = 60;
  Document d(mx + cols * (pw + mx) + 120, my + rows * (ph + my + 20) + 20);
  double lo = std::log10(cp::kTauRotationDeg3), hi = lo;
  for (Method m : r.methods)
    for (std::size_t s = 0; s < r.splits.size(); ++s) {
      const auto range = finite_log_range(r.at(s, m).rotation_volume_deg3);
      if (range.first <= range.second) {
        lo = std::min(lo, range.first);
        hi = std::max(hi, range.second);
      }
    }
  lo = std::floor(lo);
  hi = std::ceil(hi + 1e-9);
  const double step = std::max(1.0, std::ceil((hi - lo) / 6.0));
  d.text(mx, 22, "CDF of V_R (Euler ZYX, deg^3) per split, " + data_label(r.dataset, r.simulated) + ", eps = " +
                     num(r.epsilon) + ", seed " + std::to_string(r.seed) + "; dashed: tau_R = 90^3",
         12);
  for (std::size_t p = 0; p < P; ++p) {
    Panel pn;
    pn.x = mx + (p % cols) * (pw + mx);
    pn.y = my + (p / cols) * (ph + my + 20);
    pn.w = pw;
    pn.h = ph;
    pn.x0 = lo;
    pn.x1 = hi;
    pn.axes(d, "V_R [deg^3]", "share of test instances", true, step, 0.2, method_name(r.methods[p]));
    const double tau = std::log10(cp::kTauRotationDeg3);
    d.line(pn.px(tau), pn.y, pn.px(tau), pn.y + pn.h, "#000000", 1.0, "5,4");
    for (std::size_t s = 0; s < r.splits.size(); ++s) {
      std::vector<double> v = r.at(s, r.methods[p]).rotation_volume_deg3;
      const double n = double(v.size());
      std::sort(v.begin(), v.end());
      // Sampled once per pixel column: exact at the figure's resolution, and small files for 10^4 instances.
      std::vector<std::pair<double, double>> pts;
      const int columns = static_cast<int>(pn.w);
      for (int c = 0; c <= columns; ++c) {
        const double lx = lo + (hi - lo) * double(c) / double(columns);
        const double share = double(std::upper_bound(v.begin(), v.end(), std::pow(10.0, lx)) - v.begin()) / n;
        pts.emplace_back(pn.px(lx), pn.py(share));
      }
      d.polyline(pts, color(s), 1.3);
    }
  }
  for (std::size_t s = 0; s < r.splits.size(); ++s) {
    const double lx = mx + cols * (pw + mx) - 30, ly = my + 14.0 * double(s);
    d.line(lx, ly, lx + 18, ly, color(s), 2.0);
    d.text(lx + 22, ly + 4, r.splits[s].name, 10);
  }
  return d.str();
}

/// Box plot of V_t (m^3, log axis) per method, pooled over splits, regions within tau_t only: box =
/// quartiles, bar = median, whiskers = 5th and 95th percentiles; the Out count is written below.
inline std::string box_translation_volume(const EvaluationResult& r) {
  const std::size_t P = r.methods.size();
  const double mx = 80, my = 50, bw = 110, ph = 320;
  Document d(std::max(mx + P * bw + 40, 640.0), my + ph + 90);
  std::vector<std::vector<double>> logs(P);
  std::vector<std::size_t> out(P, 0);
  double lo = std::numeric_limits<double>::infinity(), hi = -lo;
  for (std::size_t p = 0; p < P; ++p) {
    for (std::size_t s = 0; s < r.splits.size(); ++s)
      for (double v : r.at(s, r.methods[p]).translation_volume_m3) {
        if (std::isfinite(v) && v > 0.0 && v <= cp::kTauTranslationM3) logs[p].push_back(std::log10(v));
        else ++out[p];
      }
    std::sort(logs[p].begin(), logs[p].end());
    if (!logs[p].empty()) {
      lo = std::min(lo, logs[p].front());
      hi = std::max(hi, logs[p].back());
    }
  }
  if (!(lo <= hi)) lo = -6, hi = 0;
  lo = std::floor(lo);
  hi = std::max(std::ceil(hi + 1e-9), lo + 1);
  Panel pn;
  pn.x = mx;
  pn.y = my;
  pn.w = P * bw;
  pn.h = ph;
  pn.x0 = 0;
  pn.x1 = double(P);
  pn.y0 = lo;
  pn.y1 = hi;
  d.rect(pn.x, pn.y, pn.w, pn.h, "none", "#333333");
  for (double v = lo; v <= hi + 1e-9; v += 1.0) {
    d.line(pn.x - 4, pn.py(v), pn.x + pn.w, pn.py(v), "#DDDDDD", 0.8);
    d.text(pn.x - 6, pn.py(v) + 3.5, "1e" + std::to_string(static_cast<int>(std::lround(v))), 10, "end");
  }
  d.text(pn.x - 50, pn.y + pn.h / 2, "V_t [m^3]", 11, "middle", -90);
  d.text(mx, 18, "V_t per method, " + data_label(r.dataset, r.simulated) + ", eps = " + num(r.epsilon) + ", seed " +
                     std::to_string(r.seed),
         12);
  d.text(mx, 34, "pooled over splits; box: quartiles, bar: median, whiskers: 5th-95th percentile; regions within tau_t = 1 m^3",
         10);
  const auto quantile = [](const std::vector<double>& v, double q) {
    const double pos = q * double(v.size() - 1);
    const std::size_t i = static_cast<std::size_t>(std::floor(pos));
    const double f = pos - double(i);
    return i + 1 < v.size() ? v[i] * (1 - f) + v[i + 1] * f : v[i];
  };
  for (std::size_t p = 0; p < P; ++p) {
    const double cx = pn.px(p + 0.5), half = bw * 0.3;
    d.text(cx, pn.y + pn.h + 18, method_name(r.methods[p]), 10, "middle");
    d.text(cx, pn.y + pn.h + 34, "Out: " + std::to_string(out[p]), 10, "middle");
    if (logs[p].empty()) {
      d.text(cx, pn.py((lo + hi) / 2), "N/A", 11, "middle");
      continue;
    }
    const auto& v = logs[p];
    const double q05 = quantile(v, 0.05), q25 = quantile(v, 0.25), q50 = quantile(v, 0.5), q75 = quantile(v, 0.75),
                 q95 = quantile(v, 0.95);
    d.line(cx, pn.py(q05), cx, pn.py(q25), "#333333");
    d.line(cx, pn.py(q75), cx, pn.py(q95), "#333333");
    d.line(cx - half / 2, pn.py(q05), cx + half / 2, pn.py(q05), "#333333");
    d.line(cx - half / 2, pn.py(q95), cx + half / 2, pn.py(q95), "#333333");
    d.rect(cx - half, pn.py(q75), 2 * half, std::max(0.5, pn.py(q25) - pn.py(q75)), color(p), "#333333");
    d.line(cx - half, pn.py(q50), cx + half, pn.py(q50), "#000000", 2.0);
  }
  return d.str();
}

/// eta_kpt, eta_R, eta_t of paper-unit (solid) and ours-pose-conformal (dashed), the whole-pose coverage
/// eta_pose of ours-pose-conformal (dashed) and ours-joint (solid) against eps; dotted: 1 - eps.
inline std::string coverage_vs_epsilon(const std::vector<CoveragePoint>& pts, const std::string& dataset,
                                       std::uint64_t seed, bool simulated = true) {
  const double mx = 70, my = 50;
  Document d(mx + 420 + 220, my + 300 + 60);
  Panel pn;
  pn.x = mx;
  pn.y = my;
  pn.w = 420;
  pn.h = 300;
  pn.x0 = 0.0;
  pn.x1 = 0.55;
  double lo = 0.4;
  for (const auto& p : pts)
    for (double v : {p.paper_unit.eta_kpt, p.paper_unit.eta_R, p.paper_unit.eta_t, p.pose_conformal.eta_kpt,
                     p.pose_conformal.eta_R, p.pose_conformal.eta_t, p.pose_conformal.eta_pose, p.joint.eta_pose})
      lo = std::min(lo, std::floor(v * 10.0) / 10.0);
  pn.y0 = lo;
  pn.y1 = 1.0;
  pn.axes(d, "epsilon", "coverage (mean over splits)", false, 0.1, 0.1,
          "Coverage vs eps, " + data_label(dataset, simulated) + ", seed " + std::to_string(seed));
  std::vector<std::pair<double, double>> target;
  for (double e = 0.0; e <= 0.55 + 1e-9; e += 0.05) target.emplace_back(pn.px(e), pn.py(std::max(lo, 1.0 - e)));
  d.polyline(target, "#000000", 1.0, "2,3");
  struct Curve {
    const char* label;
    double (*get)(const CoveragePoint&);
    std::size_t color;
    bool dashed;
  };
  const Curve curves[] = {
      {"paper-unit eta_kpt", [](const CoveragePoint& p) { return p.paper_unit.eta_kpt; }, 0, false},
      {"paper-unit eta_R", [](const CoveragePoint& p) { return p.paper_unit.eta_R; }, 1, false},
      {"paper-unit eta_t", [](const CoveragePoint& p) { return p.paper_unit.eta_t; }, 2, false},
      {"pose-conformal eta_kpt", [](const CoveragePoint& p) { return p.pose_conformal.eta_kpt; }, 0, true},
      {"pose-conformal eta_R", [](const CoveragePoint& p) { return p.pose_conformal.eta_R; }, 1, true},
      {"pose-conformal eta_t", [](const CoveragePoint& p) { return p.pose_conformal.eta_t; }, 2, true},
      {"pose-conformal eta_pose", [](const CoveragePoint& p) { return p.pose_conformal.eta_pose; }, 3, true},
      {"joint eta_pose", [](const CoveragePoint& p) { return p.joint.eta_pose; }, 4, false},
  };
  double ly = my + 10;
  for (const Curve& c : curves) {
    std::vector<std::pair<double, double>> line;
    for (const auto& p : pts) {
      line.emplace_back(pn.px(p.epsilon), pn.py(c.get(p)));
      d.circle(line.back().first, line.back().second, 2.2, color(c.color));
    }
    d.polyline(line, color(c.color), 1.6, c.dashed ? "6,4" : "");
    d.line(mx + 440, ly, mx + 470, ly, color(c.color), 2.0, c.dashed ? "6,4" : "");
    d.text(mx + 476, ly + 4, c.label, 10);
    ly += 16;
  }
  d.line(mx + 440, ly, mx + 470, ly, "#000000", 1.0, "2,3");
  d.text(mx + 476, ly + 4, "target 1 - eps", 10);
  return d.str();
}

}  // namespace svg
}  // namespace cp_eval
