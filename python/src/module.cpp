// The Python module conformal_pose._core (pybind11 + numpy): the names and keys of design.md 8.
// Arrays in, arrays out: every input is converted once to a C-contiguous float64 array (float32,
// integer and non-contiguous arrays are copied, never reinterpreted), checked for shape and NaN with
// the argument's name, and the batch runs on the C++ pool (pipeline/batch.hpp) with the GIL released.
// Public API only (design.md 7): nothing here calls conformal_pose::detail.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <cmath>
#include <cstdint>
#include <limits>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#include <conformal_pose/conformal_pose.hpp>

namespace py = pybind11;
namespace cp = conformal_pose;

namespace {

using Array = py::array_t<double, py::array::c_style | py::array::forcecast>;

constexpr double kInf = std::numeric_limits<double>::infinity();

[[noreturn]] void value_error(const std::string& what) { throw py::value_error(what); }

std::string shape_string(const py::array& a) {
  std::ostringstream s;
  s << "(";
  for (py::ssize_t d = 0; d < a.ndim(); ++d) s << (d ? ", " : "") << a.shape(d);
  if (a.ndim() == 1) s << ",";
  s << ")";
  return s.str();
}

/// `obj` as a C-contiguous float64 array of `ndim` dimensions (a copy unless it already is one).
/// Refuses non-numeric dtypes (complex, bool, object, strings): those would be misread, not converted.
Array as_array(const py::handle& obj, const char* name, int ndim) {
  if (obj.is_none()) value_error(std::string(name) + ": expected an array, got None");
  py::array raw = py::array::ensure(obj);
  if (!raw) value_error(std::string(name) + ": expected a numeric array");
  const char kind = raw.dtype().kind();
  if (kind != 'f' && kind != 'i' && kind != 'u')
    value_error(std::string(name) + ": expected a real floating-point or integer array, got dtype " +
                std::string(py::str(raw.dtype())));
  if (raw.ndim() != ndim)
    value_error(std::string(name) + ": expected " + std::to_string(ndim) + " dimensions, got shape " + shape_string(raw));
  Array a = Array::ensure(raw);
  if (!a) value_error(std::string(name) + ": cannot be converted to float64");
  return a;
}

/// Checks a.shape(d) == want[d] for want[d] >= 0; `dims` names the dimensions for the message.
void check_shape(const Array& a, const char* name, const std::vector<py::ssize_t>& want, const char* dims) {
  for (std::size_t d = 0; d < want.size(); ++d)
    if (want[d] >= 0 && a.shape(static_cast<py::ssize_t>(d)) != want[d]) {
      std::ostringstream s;
      s << name << ": expected shape " << dims << " = (";
      for (std::size_t k = 0; k < want.size(); ++k) {
        s << (k ? ", " : "");
        if (want[k] >= 0) s << want[k]; else s << "*";
      }
      s << "), got " << shape_string(a);
      value_error(s.str());
    }
}

/// NaN or inf anywhere: ValueError with the first offending index.
void check_finite(const Array& a, const char* name, bool allow_inf = false) {
  const double* p = a.data();
  const py::ssize_t n = a.size();
  for (py::ssize_t k = 0; k < n; ++k) {
    if (std::isnan(p[k]) || (!allow_inf && std::isinf(p[k]))) {
      std::ostringstream s;
      s << name << ": " << (std::isnan(p[k]) ? "NaN" : "infinite value") << " at index [";
      py::ssize_t rem = k;
      std::vector<py::ssize_t> idx(static_cast<std::size_t>(a.ndim()));
      for (py::ssize_t d = a.ndim() - 1; d >= 0; --d) {
        idx[static_cast<std::size_t>(d)] = rem % a.shape(d);
        rem /= a.shape(d);
      }
      for (std::size_t d = 0; d < idx.size(); ++d) s << (d ? ", " : "") << idx[d];
      s << "]";
      value_error(s.str());
    }
  }
}

double check_epsilon_arg(double eps) {
  if (!(eps > 0.0 && eps < 1.0)) value_error("epsilon: must lie in (0, 1), got " + std::to_string(eps));
  return eps;
}

cp::QuantileRule rule_from(const std::string& r) {
  if (r == "exact") return cp::QuantileRule::Exact;
  if (r == "paper") return cp::QuantileRule::Paper;
  value_error("rule: '" + r + "' is not one of exact|paper");
}

template <class F>
auto with_score(const std::string& name, F&& f) {
  if (name == "paper-det") return f(cp::PaperDetScore{});
  if (name == "scale") return f(cp::ScaleNormalizedScore{});
  if (name == "mahalanobis") return f(cp::MahalanobisScore{});
  if (name == "euclidean") return f(cp::EuclideanScore{});
  value_error("score: '" + name + "' is not one of paper-det|scale|mahalanobis|euclidean");
}

template <class F>
auto with_rotation(const std::string& name, F&& f) {
  if (name == cp::Tangent::name) return f(cp::Tangent{});
  if (name == cp::EulerZYX::name) return f(cp::EulerZYX{});
  if (name == cp::AxisAngle::name) return f(cp::AxisAngle{});
  value_error("rotation: '" + name + "' is not one of tangent|euler-zyx|axis-angle");
}

py::array_t<double> new_array(const std::vector<py::ssize_t>& shape) { return py::array_t<double>(shape); }

/// Predictions of M instances: means [M,N,2], covs [M,N,2,2] (N from the estimator when n >= 0).
struct PredictionArrays {
  Array means, covs;
  py::ssize_t B = 0, N = 0;
  cp::PredictionBatch view() const {
    return {static_cast<std::size_t>(B), static_cast<std::size_t>(N), means.data(), covs.data()};
  }
};

PredictionArrays prediction_arrays(const py::handle& means, const py::handle& covs, py::ssize_t n, const char* n_from) {
  PredictionArrays p;
  p.means = as_array(means, "means", 3);
  check_shape(p.means, "means", {-1, n, 2}, "[B, N, 2]");
  p.B = p.means.shape(0);
  p.N = p.means.shape(1);
  if (n < 0 && p.N < 1) value_error("means: no keypoints (N = 0)");
  p.covs = as_array(covs, "covs", 4);
  check_shape(p.covs, "covs", {p.B, p.N, 2, 2}, "[B, N, 2, 2]");
  check_finite(p.means, "means");
  check_finite(p.covs, "covs");
  (void)n_from;
  return p;
}

// ---------------------------------------------------------------------------------------------
// Calibration objects.

struct KeypointCalibration {
  double epsilon = 0.1;
  std::string score, rule;
  std::size_t n = 0, rank = 0;
  double quantile = kInf;
  bool finite = false;
  double coverage_lower = 0.0, coverage_upper = 1.0;
  py::array_t<double> scores;
};

struct PoseCalibration {
  double epsilon = 0.1;
  std::size_t n = 0;
  double rotation_scale = kInf, translation_scale = kInf;
  bool finite = false;
  // The joint rules (design.md 9), from the same records: Joint's c and block weights (fitted on the
  // first half), JointProduct's (c m_R, c m_t); inf where the quantile is not finite.
  double joint_scale = kInf, joint_rotation_weight = 1.0, joint_translation_weight = 1.0;
  double joint_product_rotation = kInf, joint_product_translation = kInf;
  bool joint_finite = false, joint_product_finite = false;
  std::string rotation, score;
  std::size_t failed_instances = 0;
};

KeypointCalibration calibrate_keypoints(const py::handle& means, const py::handle& covs, const py::handle& gt,
                                        double epsilon, const std::string& score, const std::string& rule) {
  check_epsilon_arg(epsilon);
  const cp::QuantileRule r = rule_from(rule);
  PredictionArrays p = prediction_arrays(means, covs, -1, "");
  if (p.B < 1) value_error("means: empty calibration set (M = 0)");
  Array g = as_array(gt, "keypoints_gt", 3);
  check_shape(g, "keypoints_gt", {p.B, p.N, 2}, "[M, N, 2]");
  check_finite(g, "keypoints_gt");
  return with_score(score, [&](auto tag) {
    using Score = decltype(tag);
    std::vector<double> s(static_cast<std::size_t>(p.B));
    cp::KeypointPrediction<double> pred(static_cast<std::size_t>(p.N));
    std::vector<Eigen::Vector2d> kp(static_cast<std::size_t>(p.N));
    const double* m = p.means.data();
    const double* c = p.covs.data();
    const double* x = g.data();
    for (py::ssize_t i = 0; i < p.B; ++i) {
      for (py::ssize_t k = 0; k < p.N; ++k) {
        const py::ssize_t o = i * p.N + k;
        Eigen::Matrix2d cov;
        cov << c[4 * o], c[4 * o + 1], c[4 * o + 2], c[4 * o + 3];
        try {
          pred[static_cast<std::size_t>(k)] = cp::KeypointGaussian<double>(Eigen::Vector2d(m[2 * o], m[2 * o + 1]), cov);
        } catch (const std::exception& e) {
          value_error("covs[" + std::to_string(i) + "][" + std::to_string(k) + "]: " + e.what());
        }
        kp[static_cast<std::size_t>(k)] = Eigen::Vector2d(x[2 * o], x[2 * o + 1]);
      }
      s[static_cast<std::size_t>(i)] = cp::instance_score<Score>(pred, kp);
    }
    const cp::ConformalQuantile<double> q = cp::conformal_quantile(s, epsilon, r);
    KeypointCalibration out;
    out.epsilon = epsilon;
    out.score = score;
    out.rule = rule;
    out.n = q.n;
    out.rank = q.rank;
    out.quantile = q.quantile;
    out.finite = q.finite;
    out.coverage_lower = q.coverage_lower;
    out.coverage_upper = q.coverage_upper;
    out.scores = py::array_t<double>(static_cast<py::ssize_t>(s.size()), s.data());
    return out;
  });
}

// ---------------------------------------------------------------------------------------------
// Keypoint quantile arguments.

struct KeypointQuantile {
  std::string score;
  double q;
};

/// `quantile` (not None): the result of calibrate_keypoints (its score; `score_arg` must agree) or a
/// positive float (inf allowed) with `score_arg` or the Mahalanobis score.
KeypointQuantile keypoint_quantile(const py::object& quantile, const py::object& score_arg) {
  if (py::isinstance<KeypointCalibration>(quantile)) {
    const auto& c = quantile.cast<const KeypointCalibration&>();
    if (!score_arg.is_none() && score_arg.cast<std::string>() != c.score)
      value_error("score: '" + score_arg.cast<std::string>() + "' does not match the calibration's score '" + c.score + "'");
    return {c.score, c.quantile};
  }
  const double q = quantile.cast<double>();
  if (std::isnan(q) || !(q > 0.0)) value_error("quantile: must be positive (inf allowed), got " + std::to_string(q));
  return {score_arg.is_none() ? std::string("mahalanobis") : score_arg.cast<std::string>(), q};
}

// ---------------------------------------------------------------------------------------------
// Region rules.

/// A positive scale from a calibration dict (None = inf, as the CLI's null).
double dict_scale(const py::handle& v, const std::string& what) {
  const double x = v.is_none() ? kInf : v.cast<double>();
  if (!(x > 0.0)) value_error("pose_calibration: " + what + " must be positive (inf or None allowed), got " + std::to_string(x));
  return x;
}

/// A pair [a, b] from a calibration dict.
std::pair<py::object, py::object> dict_pair(const py::dict& d, const char* key) {
  const py::object v = d[key];
  if (!py::isinstance<py::sequence>(v) || py::len(v) != 2)
    value_error(std::string("pose_calibration: ") + key + ": expected two numbers");
  const py::sequence q = v.cast<py::sequence>();
  return {q[0], q[1]};
}

/// The region options of rule `region` (unit|linearized|pose-conformal|joint|joint-product) with the
/// scales the calibrated rules take from `pose_calibration`: the result of calibrate_pose, or a dict
/// with the keys of `conformal-pose calibrate-pose` (rotation_scale, translation_scale; joint_scale,
/// joint_block_weights; joint_product_scales; null/None = inf). A calibration of another chart is refused.
cp::PoseRegionOptions region_options_from(const std::string& region, const py::object& pose_calibration,
                                          const std::string& rotation) {
  cp::PoseRegionOptions o;
  if (region == "unit") o.rule = cp::RegionRule::Unit;
  else if (region == "linearized") o.rule = cp::RegionRule::Linearized;
  else if (region == "pose-conformal") o.rule = cp::RegionRule::PoseConformal;
  else if (region == "joint") o.rule = cp::RegionRule::Joint;
  else if (region == "joint-product") o.rule = cp::RegionRule::JointProduct;
  else value_error("region: '" + region + "' is not one of unit|linearized|pose-conformal|joint|joint-product");
  const bool calibrated = o.rule == cp::RegionRule::PoseConformal || o.rule == cp::RegionRule::Joint ||
                          o.rule == cp::RegionRule::JointProduct;
  if (!calibrated) {
    if (!pose_calibration.is_none())
      value_error("pose_calibration: only with region='pose-conformal', 'joint' or 'joint-product'");
    return o;
  }
  if (pose_calibration.is_none())
    value_error("pose_calibration: required with region='" + region + "' (see calibrate_pose)");
  if (py::isinstance<PoseCalibration>(pose_calibration)) {
    const auto& c = pose_calibration.cast<const PoseCalibration&>();
    if (c.rotation != rotation)
      value_error("pose_calibration: calibrated for rotation='" + c.rotation + "', this estimator uses '" + rotation + "'");
    o.scales = {c.rotation_scale, c.translation_scale};
    o.joint_scale = {c.joint_scale, c.joint_rotation_weight, c.joint_translation_weight};
    o.joint_product_scales = {c.joint_product_rotation, c.joint_product_translation};
  } else if (py::isinstance<py::dict>(pose_calibration)) {
    const py::dict d = pose_calibration.cast<py::dict>();
    if (d.contains("rotation") && d["rotation"].cast<std::string>() != rotation)
      value_error("pose_calibration: calibrated for rotation='" + d["rotation"].cast<std::string>() +
                  "', this estimator uses '" + rotation + "'");
    const auto need = [&](const char* key) {
      if (!d.contains(key))
        value_error("pose_calibration: a dict for region='" + region + "' needs '" + key + "' (calibrate_pose writes it)");
    };
    if (o.rule == cp::RegionRule::PoseConformal) {
      need("rotation_scale");
      need("translation_scale");
      o.scales = {dict_scale(d["rotation_scale"], "rotation_scale"), dict_scale(d["translation_scale"], "translation_scale")};
    } else if (o.rule == cp::RegionRule::Joint) {
      // c was calibrated with the block weights: a scale without them would be mis-scaled silently.
      need("joint_scale");
      need("joint_block_weights");
      o.joint_scale.scale = dict_scale(d["joint_scale"], "joint_scale");
      const auto w = dict_pair(d, "joint_block_weights");
      o.joint_scale.rotation_weight = w.first.cast<double>();
      o.joint_scale.translation_weight = w.second.cast<double>();
    } else {
      need("joint_product_scales");
      const auto p = dict_pair(d, "joint_product_scales");
      o.joint_product_scales = {dict_scale(p.first, "joint_product_scales[0]"), dict_scale(p.second, "joint_product_scales[1]")};
    }
  } else {
    value_error("pose_calibration: expected the result of calibrate_pose or a dict");
  }
  const auto positive = [](double v) { return v > 0.0; };
  if (o.rule == cp::RegionRule::PoseConformal && !(positive(o.scales.rotation) && positive(o.scales.translation)))
    value_error("pose_calibration: scales must be positive (inf allowed), got " + std::to_string(o.scales.rotation) + ", " +
                std::to_string(o.scales.translation));
  if (o.rule == cp::RegionRule::Joint &&
      !(positive(o.joint_scale.scale) && positive(o.joint_scale.rotation_weight) && std::isfinite(o.joint_scale.rotation_weight) &&
        positive(o.joint_scale.translation_weight) && std::isfinite(o.joint_scale.translation_weight)))
    value_error("pose_calibration: joint_scale must be positive (inf allowed) and joint_block_weights positive and finite");
  if (o.rule == cp::RegionRule::JointProduct &&
      !(positive(o.joint_product_scales.rotation) && positive(o.joint_product_scales.translation)))
    value_error("pose_calibration: joint_product_scales must be positive (inf allowed)");
  return o;
}

// ---------------------------------------------------------------------------------------------
// Batch outputs.

/// The numpy arrays a batch writes into (PoseBatchOutput's pointers), and the dict of design.md 8.
struct BatchArrays {
  py::ssize_t B;
  py::array_t<double> R, t, eul, gn, jac, cov, rc, rs, rsc, rv, tc, ts, tsc, tv, jt, hyy, jc, js, jsc, jv;
  py::array_t<bool> near, ok;
  std::vector<cp::BatchItemStatus> status;
  std::vector<cp::PoseRegionStatus> rstatus;
  std::vector<std::string> message;
  std::vector<unsigned char> near_c;
  bool tangent, joint, regions;
  cp::PoseBatchOutput out;

  /// tangent: J_tangent and H_yy; joint: the 6-D region; regions: the chart Jacobian, Sigma_y and the blocks.
  BatchArrays(py::ssize_t b, py::ssize_t N, bool tangent_jacobian, bool joint_region, bool with_regions)
      : B(b), near(std::vector<py::ssize_t>{b}), ok(std::vector<py::ssize_t>{b}), status(static_cast<std::size_t>(b)),
        rstatus(static_cast<std::size_t>(b)), message(static_cast<std::size_t>(b)), near_c(static_cast<std::size_t>(b)),
        tangent(tangent_jacobian), joint(joint_region), regions(with_regions) {
    const py::ssize_t J = 2 * N;
    R = new_array({B, 3, 3});
    t = new_array({B, 3});
    gn = new_array({B});
    out.R = R.mutable_data();
    out.t = t.mutable_data();
    out.gradient_norm = gn.mutable_data();
    out.status = status.data();
    out.region_status = rstatus.data();
    out.message = message.data();
    out.near_singularity = near_c.data();
    if (regions) {
      eul = new_array({B, 3});
      jac = new_array({B, 6, J});
      cov = new_array({B, 6, 6});
      rc = new_array({B, 3}), rs = new_array({B, 3, 3}), rsc = new_array({B}), rv = new_array({B});
      tc = new_array({B, 3}), ts = new_array({B, 3, 3}), tsc = new_array({B}), tv = new_array({B});
      out.euler_zyx_deg = eul.mutable_data();
      out.jacobian = jac.mutable_data();
      out.pose_covariance = cov.mutable_data();
      out.rotation_center = rc.mutable_data();
      out.rotation_shape = rs.mutable_data();
      out.rotation_scale = rsc.mutable_data();
      out.rotation_volume_deg3 = rv.mutable_data();
      out.translation_center = tc.mutable_data();
      out.translation_shape = ts.mutable_data();
      out.translation_scale = tsc.mutable_data();
      out.translation_volume_m3 = tv.mutable_data();
    }
    if (tangent) {
      jt = new_array({B, 6, J});
      hyy = new_array({B, 6, 6});
      out.J_tangent = jt.mutable_data();
      out.H_yy = hyy.mutable_data();
    }
    if (joint) {
      jc = new_array({B, 6});
      js = new_array({B, 6, 6});
      jsc = new_array({B});
      jv = new_array({B});
      out.joint_center = jc.mutable_data();
      out.joint_shape = js.mutable_data();
      out.joint_scale = jsc.mutable_data();
      out.joint_volume_deg3_m3 = jv.mutable_data();
    }
  }

  py::dict pack() {
    py::list st, rst, msg;
    bool* okp = ok.mutable_data();
    bool* np = near.mutable_data();
    for (py::ssize_t i = 0; i < B; ++i) {
      const auto k = static_cast<std::size_t>(i);
      st.append(cp::to_string(status[k]));
      rst.append(cp::to_string(rstatus[k]));
      msg.append(message[k]);
      okp[i] = status[k] == cp::BatchItemStatus::Success;
      np[i] = near_c[k] != 0;
    }
    py::module_ np_mod = py::module_::import("numpy");
    py::dict d;
    d["R"] = R;
    d["t_m"] = t;
    d["gradient_norm"] = gn;
    if (regions) {
      d["euler_zyx_deg"] = eul;
      d["jacobian"] = jac;
      d["pose_covariance"] = cov;
      d["rotation_center"] = rc;
      d["rotation_shape"] = rs;
      d["rotation_scale"] = rsc;
      d["rotation_volume_deg3"] = rv;
      d["translation_center"] = tc;
      d["translation_shape"] = ts;
      d["translation_scale"] = tsc;
      d["translation_volume_m3"] = tv;
      d["region_status"] = np_mod.attr("array")(rst, py::arg("dtype") = "U");
      d["near_singularity"] = near;
    }
    d["status"] = np_mod.attr("array")(st, py::arg("dtype") = "U");
    d["ok"] = ok;
    d["message"] = msg;
    if (joint) {
      d["joint_center"] = jc;
      d["joint_shape"] = js;
      d["joint_scale"] = jsc;
      d["joint_volume_deg3_m3"] = jv;
    }
    if (tangent) {
      d["J_tangent"] = jt;
      d["H_yy"] = hyy;
    }
    return d;
  }
};

// ---------------------------------------------------------------------------------------------
// The estimator.

template <class Loss>
using Estimator = cp::PoseEstimator<cp::PinholeObjective<Loss>, cp::EpnpInitializer>;

class PyPoseEstimator {
 public:
  /// Calls f(estimator) with the prototype of the chosen loss (defined first: its return type is deduced).
  template <class F>
  auto with_estimator(F&& f) const {
    if (huber_) return f(*huber_);
    return f(*quadratic_);
  }

  PyPoseEstimator(const py::handle& camera_K, const py::handle& keypoints_3d_m, const std::string& loss,
                  double huber_delta, const std::string& rotation)
      : loss_(loss), huber_delta_(huber_delta), rotation_(rotation) {
    Array K = as_array(camera_K, "camera_K", 2);
    check_shape(K, "camera_K", {3, 3}, "[3, 3]");
    check_finite(K, "camera_K");
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) K_(r, c) = K.at(r, c);
    const cp::PinholeCamera<double> cam = [&] {
      try {
        return cp::PinholeCamera<double>(K_);  // the camera's own checks, under the argument's name
      } catch (const cp::invalid_argument& e) {
        value_error(std::string("camera_K: ") + e.what());
      }
    }();
    Array P = as_array(keypoints_3d_m, "keypoints_3d_m", 2);
    check_shape(P, "keypoints_3d_m", {-1, 3}, "[N, 3]");
    check_finite(P, "keypoints_3d_m");
    if (P.shape(0) < 4)
      value_error("keypoints_3d_m: " + std::to_string(P.shape(0)) + " points, at least 4 are needed (N >= 4)");
    for (py::ssize_t n = 0; n < P.shape(0); ++n) points_.emplace_back(P.at(n, 0), P.at(n, 1), P.at(n, 2));
    with_rotation(rotation_, [](auto) { return 0; });  // validates the name
    if (loss_ == "huber") {
      if (!(huber_delta > 0.0) || !std::isfinite(huber_delta))
        value_error("huber_delta: must be positive and finite, got " + std::to_string(huber_delta));
      huber_ = std::make_unique<Estimator<cp::HuberLoss>>(cp::PinholeObjective<cp::HuberLoss>(cam, points_, cp::HuberLoss(huber_delta)),
                                                          cp::EpnpInitializer(cam, points_));
    } else if (loss_ == "quadratic") {
      quadratic_ = std::make_unique<Estimator<cp::QuadraticLoss>>(
          cp::PinholeObjective<cp::QuadraticLoss>(cam, points_, cp::QuadraticLoss{}), cp::EpnpInitializer(cam, points_));
    } else {
      value_error("loss: '" + loss_ + "' is not one of huber|quadratic");
    }
  }

  py::ssize_t size() const { return static_cast<py::ssize_t>(points_.size()); }

  py::dict estimate(const py::handle& means, const py::handle& covs, const py::object& quantile, const std::string& region,
                    const py::object& pose_calibration, const py::object& score_arg, unsigned threads,
                    bool tangent_jacobian) const {
    if (quantile.is_none()) value_error("quantile: required (a float or the result of calibrate_keypoints)");
    const KeypointQuantile kq = keypoint_quantile(quantile, score_arg);
    const std::string& score = kq.score;
    const double q = kq.q;
    const cp::PoseRegionOptions options = region_options(region, pose_calibration);
    PredictionArrays p = prediction_arrays(means, covs, size(), "keypoints_3d_m");
    return with_score(score, [&](auto tag) {
      using Score = decltype(tag);
      return run(p.B, tangent_jacobian, region, [&](const auto& est, auto param, const cp::PoseBatchOutput& out) {
        using Param = decltype(param);
        const cp::PredictionBatch in = p.view();
        py::gil_scoped_release release;
        cp::estimate_batch<Param, Score>(est, in, q, options, out, cp::BatchOptions{threads});
      });
    });
  }

  py::dict estimate_balls(const py::handle& centers, const py::handle& radii, const std::string& region,
                          const py::object& pose_calibration, unsigned threads, bool tangent_jacobian) const {
    const cp::PoseRegionOptions options = region_options(region, pose_calibration);
    Array c = as_array(centers, "centers", 3);
    check_shape(c, "centers", {-1, size(), 2}, "[B, N, 2]");
    Array r = as_array(radii, "radii", 2);
    check_shape(r, "radii", {c.shape(0), size()}, "[B, N]");
    check_finite(c, "centers");
    check_finite(r, "radii");
    const double* rp = r.data();
    for (py::ssize_t k = 0; k < r.size(); ++k)
      if (!(rp[k] > 0.0))
        value_error("radii[" + std::to_string(k / size()) + "][" + std::to_string(k % size()) + "]: must be positive, got " +
                    std::to_string(rp[k]));
    const cp::BallBatch in{static_cast<std::size_t>(c.shape(0)), static_cast<std::size_t>(size()), c.data(), r.data()};
    return run(c.shape(0), tangent_jacobian, region, [&](const auto& est, auto param, const cp::PoseBatchOutput& out) {
      using Param = decltype(param);
      py::gil_scoped_release release;
      cp::estimate_batch<Param>(est, in, options, out, cp::BatchOptions{threads});
    });
  }

  PoseCalibration calibrate_pose(const py::handle& means, const py::handle& covs, const py::handle& R_gt,
                                 const py::handle& t_gt, const py::object& quantile, double epsilon,
                                 const py::object& score_arg, const std::string& rule, unsigned threads) const {
    check_epsilon_arg(epsilon);
    const cp::QuantileRule qr = rule_from(rule);
    std::string score = "mahalanobis";
    double q = 0.0;
    if (py::isinstance<KeypointCalibration>(quantile)) {
      const auto& c = quantile.cast<const KeypointCalibration&>();
      score = c.score;
      q = c.quantile;
    } else {
      if (quantile.is_none()) value_error("quantile: required (a float or the result of calibrate_keypoints)");
      q = quantile.cast<double>();
      if (!score_arg.is_none()) score = score_arg.cast<std::string>();
    }
    if (!(q > 0.0) || !std::isfinite(q))
      value_error("quantile: must be positive and finite for a pose calibration, got " + std::to_string(q));
    PredictionArrays p = prediction_arrays(means, covs, size(), "keypoints_3d_m");
    if (p.B < 1) value_error("means: empty calibration set (M = 0)");
    Array R = as_array(R_gt, "R_gt", 3);
    check_shape(R, "R_gt", {p.B, 3, 3}, "[M, 3, 3]");
    Array t = as_array(t_gt, "t_gt", 2);
    check_shape(t, "t_gt", {p.B, 3}, "[M, 3]");
    check_finite(R, "R_gt");
    check_finite(t, "t_gt");
    PoseCalibration out;
    with_score(score, [&](auto tag) {
      using Score = decltype(tag);
      return with_estimator([&](const auto& est) {
        return with_rotation(rotation_, [&](auto param) {
          using Param = decltype(param);
          const cp::PredictionBatch in = p.view();
          cp::PoseScaleCalibration cal;
          {
            py::gil_scoped_release release;
            const auto records = cp::pose_calibration_records_batch<Param, Score>(est, in, q, R.data(), t.data(),
                                                                                  cp::BatchOptions{threads});
            cal = cp::calibrate_pose_scales(records, epsilon, qr);
          }
          out.epsilon = epsilon;
          out.n = cal.n;
          out.rotation_scale = cal.rotation.finite ? cal.scales.rotation : kInf;
          out.translation_scale = cal.translation.finite ? cal.scales.translation : kInf;
          out.finite = cal.finite;
          out.joint_scale = cal.joint.finite ? cal.joint.scale.scale : kInf;
          out.joint_rotation_weight = cal.joint.scale.rotation_weight;
          out.joint_translation_weight = cal.joint.scale.translation_weight;
          out.joint_finite = cal.joint.finite;
          out.joint_product_rotation = cal.joint_product.finite ? cal.joint_product.scales.rotation : kInf;
          out.joint_product_translation = cal.joint_product.finite ? cal.joint_product.scales.translation : kInf;
          out.joint_product_finite = cal.joint_product.finite;
          out.rotation = rotation_;
          out.score = score;
          out.failed_instances = cal.invalid;
          return 0;
        });
      });
    });
    return out;
  }

  const std::string& rotation() const { return rotation_; }
  const std::string& loss() const { return loss_; }
  double huber_delta() const { return huber_delta_; }
  py::array_t<double> camera_K() const {
    py::array_t<double> a({3, 3});
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) a.mutable_at(r, c) = K_(r, c);
    return a;
  }
  py::array_t<double> keypoints_3d_m() const {
    py::array_t<double> a({size(), py::ssize_t(3)});
    for (py::ssize_t n = 0; n < size(); ++n)
      for (int c = 0; c < 3; ++c) a.mutable_at(n, c) = points_[static_cast<std::size_t>(n)](c);
    return a;
  }

 private:
  cp::PoseRegionOptions region_options(const std::string& region, const py::object& pose_calibration) const {
    return region_options_from(region, pose_calibration, rotation_);
  }

  /// Allocates the outputs, calls solve(estimator, Param{}, out), and packs the dict.
  template <class Solve>
  py::dict run(py::ssize_t B, bool tangent_jacobian, const std::string& region, Solve&& solve) const {
    BatchArrays a(B, size(), tangent_jacobian, region == "joint", true);
    with_estimator([&](const auto& est) {
      return with_rotation(rotation_, [&](auto param) {
        solve(est, param, a.out);
        return 0;
      });
    });
    py::dict d = a.pack();
    d["rotation"] = rotation_;
    d["region"] = region;
    return d;
  }

  Eigen::Matrix3d K_;
  std::vector<Eigen::Vector3d> points_;
  std::string loss_;
  double huber_delta_;
  std::string rotation_;
  std::unique_ptr<Estimator<cp::HuberLoss>> huber_;
  std::unique_ptr<Estimator<cp::QuadraticLoss>> quadratic_;
};

// ---------------------------------------------------------------------------------------------
// Raw correspondences, per-item geometry (the forward of conformal_pose.torch.pnp).

/// An array of `ndim_shared` dimensions (shared by all items) or one more (per item, first
/// dimension B): which one, and the array.
std::pair<Array, bool> shared_or_per_item(const py::handle& obj, const char* name, int ndim_shared, py::ssize_t B,
                                          const std::vector<py::ssize_t>& tail, const char* dims_shared,
                                          const char* dims_item) {
  if (obj.is_none()) value_error(std::string(name) + ": expected an array, got None");
  py::array raw = py::array::ensure(obj);
  if (!raw) value_error(std::string(name) + ": expected a numeric array");
  const bool per_item = raw.ndim() == ndim_shared + 1;
  if (!per_item && raw.ndim() != ndim_shared)
    value_error(std::string(name) + ": expected shape " + dims_shared + " or " + dims_item + ", got " + shape_string(raw));
  Array a = as_array(obj, name, per_item ? ndim_shared + 1 : ndim_shared);
  std::vector<py::ssize_t> want;
  if (per_item) want.push_back(B);
  want.insert(want.end(), tail.begin(), tail.end());
  check_shape(a, name, want, per_item ? dims_item : dims_shared);
  check_finite(a, name);
  return {a, per_item};
}

py::dict pnp_batch(const py::handle& x2d_h, const py::handle& x3d_h, const py::handle& K_h, const py::object& cov_h,
                   const py::object& weights_h, const std::string& loss, double huber_delta, const py::object& quantile,
                   const py::object& score_arg, const std::string& region, const py::object& pose_calibration,
                   const std::string& rotation, unsigned threads) {
  Array x2d = as_array(x2d_h, "x2d", 3);
  check_shape(x2d, "x2d", {-1, -1, 2}, "[B, N, 2]");
  check_finite(x2d, "x2d");
  const py::ssize_t B = x2d.shape(0), N = x2d.shape(1);
  if (N < 4) value_error("x2d: " + std::to_string(N) + " keypoints, at least 4 are needed (N >= 4)");
  const auto [x3d, x3d_item] = shared_or_per_item(x3d_h, "x3d", 2, B, {N, 3}, "[N, 3]", "[B, N, 3]");
  const auto [K, K_item] = shared_or_per_item(K_h, "K", 2, B, {3, 3}, "[3, 3]", "[B, 3, 3]");
  Array cov, weights;
  if (!cov_h.is_none()) {
    cov = as_array(cov_h, "cov", 4);
    check_shape(cov, "cov", {B, N, 2, 2}, "[B, N, 2, 2]");
    check_finite(cov, "cov");
  }
  if (!weights_h.is_none()) {
    weights = as_array(weights_h, "weights", 2);
    check_shape(weights, "weights", {B, N}, "[B, N]");
    check_finite(weights, "weights");
  }
  // Without a quantile: the pose and J only (unbounded keypoint regions, q = inf).
  const bool with_regions = !quantile.is_none();
  const KeypointQuantile kq = with_regions ? keypoint_quantile(quantile, score_arg) : KeypointQuantile{"mahalanobis", kInf};
  const std::string& score = kq.score;
  const double q = kq.q;
  if (!with_regions && (region != "unit" || !pose_calibration.is_none()))
    value_error("region: a pose region needs the keypoint quantile (quantile=...)");
  const cp::PoseRegionOptions options = region_options_from(region, pose_calibration, rotation);
  cp::CorrespondenceBatch in;
  in.batch = static_cast<std::size_t>(B);
  in.keypoints = static_cast<std::size_t>(N);
  in.x2d = x2d.data();
  in.x3d = x3d.data();
  in.x3d_per_item = x3d_item;
  in.K = K.data();
  in.K_per_item = K_item;
  in.covs = cov_h.is_none() ? nullptr : cov.data();
  in.weights = weights_h.is_none() ? nullptr : weights.data();
  BatchArrays a(B, N, true, region == "joint", with_regions);
  const auto solve = [&](const auto& loss_fn) {
    with_rotation(rotation, [&](auto param) {
      using Param = decltype(param);
      return with_score(score, [&](auto tag) {
        using Score = decltype(tag);
        py::gil_scoped_release release;
        cp::estimate_correspondence_batch<Param, Score>(loss_fn, in, q, options, a.out, cp::BatchOptions{threads});
        return 0;
      });
    });
  };
  if (loss == "huber") {
    if (!(huber_delta > 0.0) || !std::isfinite(huber_delta))
      value_error("huber_delta: must be positive and finite, got " + std::to_string(huber_delta));
    solve(cp::HuberLoss(huber_delta));
  } else if (loss == "quadratic") {
    solve(cp::QuadraticLoss{});
  } else {
    value_error("loss: '" + loss + "' is not one of huber|quadratic");
  }
  py::dict d = a.pack();
  d["rotation"] = rotation;
  d["region"] = with_regions ? py::object(py::str(region)) : py::object(py::none());
  return d;
}

// ---------------------------------------------------------------------------------------------
// Heatmaps, membership, metrics.

py::tuple gaussians_from_heatmaps(const py::handle& heatmaps, double stride, double offset, double pixel_variance) {
  Array h = as_array(heatmaps, "heatmaps", 4);
  check_finite(h, "heatmaps");
  if (!(stride > 0.0) || !std::isfinite(stride)) value_error("stride: must be positive and finite");
  if (!std::isfinite(offset)) value_error("offset: must be finite");
  if (!(pixel_variance >= 0.0) || !std::isfinite(pixel_variance)) value_error("pixel_variance: must be >= 0 and finite");
  const py::ssize_t B = h.shape(0), N = h.shape(1), H = h.shape(2), W = h.shape(3);
  if (H < 1 || W < 1) value_error("heatmaps: empty maps, got shape " + shape_string(h));
  auto means = new_array({B, N, 2});
  auto covs = new_array({B, N, 2, 2});
  const double* src = h.data();
  double* m = means.mutable_data();
  double* c = covs.mutable_data();
  py::ssize_t bad = -1;
  {
    py::gil_scoped_release release;
    for (py::ssize_t k = 0; k < B * N && bad < 0; ++k) {
      const double* map = src + k * H * W;
      // Two passes (mean, then centred moments): one-pass moments cancel catastrophically.
      double s = 0.0, su = 0.0, sv = 0.0;
      for (py::ssize_t v = 0; v < H; ++v)
        for (py::ssize_t u = 0; u < W; ++u) {
          const double w = std::max(0.0, map[v * W + u]);
          s += w;
          su += w * static_cast<double>(u);
          sv += w * static_cast<double>(v);
        }
      if (!(s > 0.0)) {
        bad = k;
        break;
      }
      const double mu = su / s, mv = sv / s;
      double cuu = 0.0, cuv = 0.0, cvv = 0.0;
      for (py::ssize_t v = 0; v < H; ++v)
        for (py::ssize_t u = 0; u < W; ++u) {
          const double w = std::max(0.0, map[v * W + u]);
          const double du = static_cast<double>(u) - mu, dv = static_cast<double>(v) - mv;
          cuu += w * du * du;
          cuv += w * du * dv;
          cvv += w * dv * dv;
        }
      const double s2 = stride * stride;
      m[2 * k] = stride * mu + offset;
      m[2 * k + 1] = stride * mv + offset;
      c[4 * k] = s2 * (cuu / s + pixel_variance);
      c[4 * k + 1] = c[4 * k + 2] = s2 * (cuv / s);
      c[4 * k + 3] = s2 * (cvv / s + pixel_variance);
    }
  }
  if (bad >= 0)
    value_error("heatmaps[" + std::to_string(bad / N) + ", " + std::to_string(bad % N) + "]: no positive mass");
  return py::make_tuple(means, covs);
}

/// Keypoint regions at quantile q under a score: centres [B,N,2], shapes [B,N,2,2] (inf when unbounded).
py::dict keypoint_regions(const py::handle& means, const py::handle& covs, double q, const std::string& score) {
  if (std::isnan(q) || !(q > 0.0)) value_error("quantile: must be positive (inf allowed)");
  PredictionArrays p = prediction_arrays(means, covs, -1, "");
  auto centers = new_array({p.B, p.N, 2});
  auto shapes = new_array({p.B, p.N, 2, 2});
  py::array_t<double> radius(std::vector<py::ssize_t>{p.B});
  with_score(score, [&](auto tag) {
    using Score = decltype(tag);
    const double* m = p.means.data();
    const double* c = p.covs.data();
    double* oc = centers.mutable_data();
    double* os = shapes.mutable_data();
    cp::KeypointRegions<double> regs(static_cast<std::size_t>(p.N));
    for (py::ssize_t i = 0; i < p.B; ++i) {
      for (py::ssize_t k = 0; k < p.N; ++k) {
        const py::ssize_t o = i * p.N + k;
        Eigen::Matrix2d cov;
        cov << c[4 * o], c[4 * o + 1], c[4 * o + 2], c[4 * o + 3];
        try {
          const cp::KeypointGaussian<double> g(Eigen::Vector2d(m[2 * o], m[2 * o + 1]), cov);
          regs[static_cast<std::size_t>(k)] = cp::score_region<Score>(g, q);
        } catch (const std::exception& e) {
          value_error("covs[" + std::to_string(i) + "][" + std::to_string(k) + "]: " + e.what());
        }
        const auto& r = regs[static_cast<std::size_t>(k)];
        oc[2 * o] = r.center()(0);
        oc[2 * o + 1] = r.center()(1);
        for (int e = 0; e < 4; ++e) os[4 * o + e] = r.shape()(e / 2, e % 2);
      }
      radius.mutable_at(i) = cp::mean_region_radius_px(regs);
    }
    return 0;
  });
  py::dict d;
  d["center"] = centers;
  d["shape"] = shapes;
  d["mean_radius_px"] = radius;
  return d;
}

/// Per keypoint and per instance: is keypoints_gt inside the ellipse {x : (x-c)^T S^-1 (x-c) <= 1}?
py::dict keypoints_in_regions(const py::handle& centers_h, const py::handle& shapes_h, const py::handle& gt_h) {
  Array c = as_array(centers_h, "centers", 3);
  check_shape(c, "centers", {-1, -1, 2}, "[B, N, 2]");
  Array s = as_array(shapes_h, "shapes", 4);
  check_shape(s, "shapes", {c.shape(0), c.shape(1), 2, 2}, "[B, N, 2, 2]");
  Array g = as_array(gt_h, "keypoints_gt", 3);
  check_shape(g, "keypoints_gt", {c.shape(0), c.shape(1), 2}, "[B, N, 2]");
  check_finite(c, "centers");
  check_finite(s, "shapes", true);
  check_finite(g, "keypoints_gt");
  const py::ssize_t B = c.shape(0), N = c.shape(1);
  py::array_t<bool> each(std::vector<py::ssize_t>{B, N}), all(std::vector<py::ssize_t>{B});
  for (py::ssize_t i = 0; i < B; ++i) {
    bool a = true;
    for (py::ssize_t k = 0; k < N; ++k) {
      const py::ssize_t o = i * N + k;
      const double* S = s.data() + 4 * o;
      bool inside = true;
      if (std::isfinite(S[0]) && std::isfinite(S[1]) && std::isfinite(S[2]) && std::isfinite(S[3])) {
        Eigen::Matrix2d M;
        M << S[0], S[1], S[2], S[3];
        cp::KeypointRegion<double> r;
        try {
          r = cp::KeypointRegion<double>::ellipse(Eigen::Vector2d(c.data()[2 * o], c.data()[2 * o + 1]), M);
        } catch (const std::exception& e) {
          value_error("shapes[" + std::to_string(i) + "][" + std::to_string(k) + "]: " + e.what());
        }
        inside = r.contains(Eigen::Vector2d(g.data()[2 * o], g.data()[2 * o + 1]));
      }
      each.mutable_at(i, k) = inside;
      a = a && inside;
    }
    all.mutable_at(i) = a;
  }
  py::dict d;
  d["each"] = each;
  d["all"] = all;
  return d;
}

/// Whether true poses lie in the regions of an estimate() result (chart from the result).
py::dict pose_region_contains(const py::dict& result, const py::handle& R_gt, const py::handle& t_gt) {
  for (const char* k : {"R", "t_m", "rotation_center", "rotation_shape", "rotation_scale", "translation_shape",
                        "translation_scale", "ok", "rotation"})
    if (!result.contains(k)) value_error(std::string("result: missing key '") + k + "' (pass the dict estimate() returned)");
  const std::string rotation = result["rotation"].cast<std::string>();
  Array R = as_array(result["R"], "result['R']", 3);
  const py::ssize_t B = R.shape(0);
  Array t = as_array(result["t_m"], "result['t_m']", 2);
  Array rs = as_array(result["rotation_shape"], "result['rotation_shape']", 3);
  Array rsc = as_array(result["rotation_scale"], "result['rotation_scale']", 1);
  Array ts = as_array(result["translation_shape"], "result['translation_shape']", 3);
  Array tsc = as_array(result["translation_scale"], "result['translation_scale']", 1);
  py::array_t<bool, py::array::c_style | py::array::forcecast> ok = py::array_t<bool, py::array::c_style | py::array::forcecast>::ensure(result["ok"]);
  Array Rg = as_array(R_gt, "R_gt", 3);
  check_shape(Rg, "R_gt", {B, 3, 3}, "[B, 3, 3]");
  Array tg = as_array(t_gt, "t_gt", 2);
  check_shape(tg, "t_gt", {B, 3}, "[B, 3]");
  check_finite(Rg, "R_gt");
  check_finite(tg, "t_gt");
  // The Joint rule's pose test is the 6-D ellipsoid; its blocks are the shadows (rotation, translation).
  const bool joint = result.contains("region") && result["region"].cast<std::string>() == "joint";
  Array js, jsc;
  if (joint) {
    for (const char* k : {"joint_shape", "joint_scale"})
      if (!result.contains(k)) value_error(std::string("result: missing key '") + k + "' (pass the dict estimate() returned)");
    js = as_array(result["joint_shape"], "result['joint_shape']", 3);
    check_shape(js, "result['joint_shape']", {B, 6, 6}, "[B, 6, 6]");
    jsc = as_array(result["joint_scale"], "result['joint_scale']", 1);
    check_shape(jsc, "result['joint_scale']", {B}, "[B]");
  }
  py::array_t<bool> in_r(std::vector<py::ssize_t>{B}), in_t(std::vector<py::ssize_t>{B}), in_p(std::vector<py::ssize_t>{B});
  with_rotation(rotation, [&](auto param) {
    using Param = decltype(param);
    for (py::ssize_t i = 0; i < B; ++i) {
      bool a = false, b = false, c = false;
      if (ok.at(i)) {
        const Eigen::Matrix3d Rh = Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(R.data() + 9 * i);
        const Eigen::Matrix3d Rt = Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(Rg.data() + 9 * i);
        if (!cp::is_rotation(Rt)) value_error("R_gt[" + std::to_string(i) + "]: not a rotation");
        cp::Ellipsoid3 er, et;
        er.shape = Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(rs.data() + 9 * i);
        er.scale = rsc.at(i);
        et.shape = Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(ts.data() + 9 * i);
        et.scale = tsc.at(i);
        const Eigen::Vector3d dt(tg.data()[3 * i] - t.data()[3 * i], tg.data()[3 * i + 1] - t.data()[3 * i + 1],
                                 tg.data()[3 * i + 2] - t.data()[3 * i + 2]);
        const Eigen::Vector3d dr = Param::error(Rt, Rh);
        a = er.contains_offset(dr);
        b = et.contains_offset(dt);
        c = a && b;
        if (joint) {
          cp::Ellipsoid6 e;
          e.shape = Eigen::Map<const Eigen::Matrix<double, 6, 6, Eigen::RowMajor>>(js.data() + 36 * i);
          e.scale = jsc.at(i);
          cp::Vector6d d;
          d << dr, dt;
          c = e.contains_offset(d);
        }
      }
      in_r.mutable_at(i) = a;
      in_t.mutable_at(i) = b;
      in_p.mutable_at(i) = c;
    }
    return 0;
  });
  py::dict d;
  d["rotation"] = in_r;
  d["translation"] = in_t;
  d["pose"] = in_p;
  return d;
}

py::array_t<double> mean_reprojection_error_px(const py::handle& camera_K, const py::handle& pts_h, const py::handle& R_h,
                                               const py::handle& t_h, const py::handle& gt_h) {
  Array K = as_array(camera_K, "camera_K", 2);
  check_shape(K, "camera_K", {3, 3}, "[3, 3]");
  check_finite(K, "camera_K");
  Array P = as_array(pts_h, "keypoints_3d_m", 2);
  check_shape(P, "keypoints_3d_m", {-1, 3}, "[N, 3]");
  check_finite(P, "keypoints_3d_m");
  Array R = as_array(R_h, "R", 3);
  check_shape(R, "R", {-1, 3, 3}, "[B, 3, 3]");
  const py::ssize_t B = R.shape(0), N = P.shape(0);
  Array t = as_array(t_h, "t", 2);
  check_shape(t, "t", {B, 3}, "[B, 3]");
  Array g = as_array(gt_h, "keypoints_2d_gt", 3);
  check_shape(g, "keypoints_2d_gt", {B, N, 2}, "[B, N, 2]");
  check_finite(g, "keypoints_2d_gt");
  Eigen::Matrix3d Km;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) Km(r, c) = K.at(r, c);
  const cp::PinholeCamera<double> cam(Km);
  std::vector<Eigen::Vector3d> pts(static_cast<std::size_t>(N));
  for (py::ssize_t n = 0; n < N; ++n) pts[static_cast<std::size_t>(n)] = Eigen::Vector3d(P.at(n, 0), P.at(n, 1), P.at(n, 2));
  py::array_t<double> out(std::vector<py::ssize_t>{B});
  std::vector<Eigen::Vector2d> kp(static_cast<std::size_t>(N));
  for (py::ssize_t i = 0; i < B; ++i) {
    cp::Pose<double> pose;
    pose.R = Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(R.data() + 9 * i);
    pose.t = Eigen::Map<const Eigen::Vector3d>(t.data() + 3 * i);
    for (py::ssize_t n = 0; n < N; ++n)
      kp[static_cast<std::size_t>(n)] = Eigen::Vector2d(g.data()[2 * (i * N + n)], g.data()[2 * (i * N + n) + 1]);
    // A failed estimate (NaN pose) is not accurate: +inf, as a point behind the camera.
    out.mutable_at(i) = (cp::all_finite(pose.R) && cp::all_finite(pose.t)) ? cp::mean_reprojection_error_px(cam, pose, pts, kp) : kInf;
  }
  return out;
}

py::dict method_metrics(const py::handle& accurate, const py::handle& kpt_covered, const py::handle& mean_radius_px,
                        const py::handle& rot_inside, const py::handle& rot_volume, const py::handle& trans_inside,
                        const py::handle& trans_volume, const py::object& rot_inside_tangent,
                        const py::object& microseconds, double tau_R, double tau_t) {
  auto vec = [](const py::handle& h, const char* name) {
    Array a = as_array(h, name, 1);
    const double* p = a.data();
    for (py::ssize_t k = 0; k < a.size(); ++k)
      if (std::isnan(p[k])) value_error(std::string(name) + ": NaN at index [" + std::to_string(k) + "]");
    return a;
  };
  Array acc = vec(accurate, "accurate"), kc = vec(kpt_covered, "kpt_covered"), rad = vec(mean_radius_px, "mean_radius_px");
  Array ri = vec(rot_inside, "rot_inside"), rv = vec(rot_volume, "rot_volume"), ti = vec(trans_inside, "trans_inside"),
        tv = vec(trans_volume, "trans_volume");
  const py::ssize_t n = acc.size();
  const bool has_rit = !rot_inside_tangent.is_none(), has_us = !microseconds.is_none();
  Array rit = has_rit ? vec(rot_inside_tangent, "rot_inside_tangent") : Array(std::vector<py::ssize_t>{n});
  Array us = has_us ? vec(microseconds, "microseconds") : Array(std::vector<py::ssize_t>{n});
  for (const auto& [a, name] : std::vector<std::pair<const Array*, const char*>>{
           {&kc, "kpt_covered"}, {&rad, "mean_radius_px"}, {&ri, "rot_inside"}, {&rv, "rot_volume"},
           {&ti, "trans_inside"}, {&tv, "trans_volume"}})
    if (a->size() != n) value_error(std::string(name) + ": length " + std::to_string(a->size()) + ", 'accurate' has " + std::to_string(n));
  if (has_rit && rit.size() != n) value_error("rot_inside_tangent: length differs from 'accurate'");
  if (has_us && us.size() != n) value_error("microseconds: length differs from 'accurate'");
  cp::VolumeThresholds tau;
  tau.rotation_deg3 = tau_R;
  tau.translation_m3 = tau_t;
  cp::MethodMetrics mm(tau);
  for (py::ssize_t i = 0; i < n; ++i) {
    cp::InstanceRecord r;
    r.accurate = acc.at(i) != 0.0;
    r.kpt_covered = kc.at(i) != 0.0;
    r.mean_radius_px = rad.at(i);
    r.rot_inside = ri.at(i) != 0.0;
    r.rot_volume = rv.at(i);
    r.trans_inside = ti.at(i) != 0.0;
    r.trans_volume = tv.at(i);
    r.rot_inside_tangent = has_rit ? rit.at(i) != 0.0 : r.rot_inside;
    r.microseconds = has_us ? us.at(i) : 0.0;
    try {
      mm.add(r);
    } catch (const std::exception& e) {
      value_error("instance " + std::to_string(i) + ": " + e.what());
    }
  }
  const cp::MethodSummary s = mm.summary();
  py::dict d;
  d["acc"] = s.acc;
  d["eta_kpt"] = s.eta_kpt;
  d["mean_radius_px"] = s.mean_radius_px;
  d["eta_R"] = s.eta_R;
  d["eta_t"] = s.eta_t;
  d["eta_R_tangent"] = s.eta_R_tangent;
  d["V_R_1e3deg3"] = s.V_R_1e3deg3 ? py::object(py::float_(*s.V_R_1e3deg3)) : py::object(py::none());
  d["V_t_1e-3m3"] = s.V_t_1em3m3 ? py::object(py::float_(*s.V_t_1em3m3)) : py::object(py::none());
  d["out_R"] = s.out_R;
  d["out_t"] = s.out_t;
  d["instances"] = s.instances;
  d["us_per_instance"] = s.us_per_instance;
  return d;
}

}  // namespace

PYBIND11_MODULE(_core, m) {
  m.doc() = "conformal_pose: deterministic 6D pose confidence regions with conformal coverage (C++ core)";
  // Misuse reported by the C++ core (conformal_pose::invalid_argument) arrives as ValueError.
  py::register_exception<cp::invalid_argument>(m, "InvalidArgument", PyExc_ValueError);

  py::class_<KeypointCalibration>(m, "KeypointCalibration")
      .def_readonly("epsilon", &KeypointCalibration::epsilon)
      .def_readonly("score", &KeypointCalibration::score)
      .def_readonly("rule", &KeypointCalibration::rule)
      .def_readonly("n", &KeypointCalibration::n)
      .def_readonly("rank", &KeypointCalibration::rank)
      .def_readonly("quantile", &KeypointCalibration::quantile, "the conformal quantile; inf when not finite")
      .def_readonly("finite", &KeypointCalibration::finite)
      .def_readonly("coverage_lower", &KeypointCalibration::coverage_lower)
      .def_readonly("coverage_upper", &KeypointCalibration::coverage_upper)
      .def_readonly("scores", &KeypointCalibration::scores, "the M instance scores, input order")
      .def("__repr__", [](const KeypointCalibration& c) {
        return "KeypointCalibration(n=" + std::to_string(c.n) + ", rank=" + std::to_string(c.rank) +
               ", quantile=" + std::to_string(c.quantile) + ", score='" + c.score + "', epsilon=" + std::to_string(c.epsilon) + ")";
      });

  py::class_<PoseCalibration>(m, "PoseCalibration")
      .def_readonly("epsilon", &PoseCalibration::epsilon)
      .def_readonly("n", &PoseCalibration::n)
      .def_readonly("rotation_scale", &PoseCalibration::rotation_scale, "c_R; inf when not finite")
      .def_readonly("translation_scale", &PoseCalibration::translation_scale, "c_t; inf when not finite")
      .def_readonly("joint_scale", &PoseCalibration::joint_scale, "the Joint rule's c; inf when not finite")
      .def_property_readonly("joint_block_weights", [](const PoseCalibration& c) {
        return py::make_tuple(c.joint_rotation_weight, c.joint_translation_weight);
      }, "the Joint rule's block weights (w_R, w_t), fitted on the first half of the instances")
      .def_property_readonly("joint_product_scales", [](const PoseCalibration& c) {
        return py::make_tuple(c.joint_product_rotation, c.joint_product_translation);
      }, "the JointProduct rule's (c m_R, c m_t); inf when not finite")
      .def_readonly("joint_finite", &PoseCalibration::joint_finite)
      .def_readonly("joint_product_finite", &PoseCalibration::joint_product_finite)
      .def_readonly("finite", &PoseCalibration::finite)
      .def_readonly("rotation", &PoseCalibration::rotation)
      .def_readonly("score", &PoseCalibration::score)
      .def_readonly("failed_instances", &PoseCalibration::failed_instances)
      .def("__repr__", [](const PoseCalibration& c) {
        return "PoseCalibration(n=" + std::to_string(c.n) + ", rotation_scale=" + std::to_string(c.rotation_scale) +
               ", translation_scale=" + std::to_string(c.translation_scale) + ", rotation='" + c.rotation + "')";
      });

  m.def("calibrate_keypoints", &calibrate_keypoints, py::arg("means"), py::arg("covs"), py::arg("keypoints_gt"),
        py::arg("epsilon"), py::arg("score") = "mahalanobis", py::arg("rule") = "exact",
        "Conformal keypoint quantile from a calibration set: means[M,N,2], covs[M,N,2,2], keypoints_gt[M,N,2].");

  py::class_<PyPoseEstimator>(m, "PoseEstimator")
      .def(py::init<const py::handle&, const py::handle&, const std::string&, double, const std::string&>(),
           py::arg("camera_K"), py::arg("keypoints_3d_m"), py::arg("loss") = "huber", py::arg("huber_delta") = 1.345,
           py::arg("rotation") = "tangent")
      .def("estimate", &PyPoseEstimator::estimate, py::arg("means"), py::arg("covs"), py::arg("quantile"),
           py::arg("region") = "unit", py::arg("pose_calibration") = py::none(), py::arg("score") = py::none(),
           py::arg("threads") = 0u, py::arg("tangent_jacobian") = false,
           "Pose, IFT Jacobian and pose regions of B instances: means[B,N,2], covs[B,N,2,2]. The GIL is released.")
      .def("estimate_balls", &PyPoseEstimator::estimate_balls, py::arg("centers"), py::arg("radii"),
           py::arg("region") = "unit", py::arg("pose_calibration") = py::none(), py::arg("threads") = 0u,
           py::arg("tangent_jacobian") = false, "The same from calibrated balls: centers[B,N,2], radii[B,N].")
      .def("calibrate_pose", &PyPoseEstimator::calibrate_pose, py::arg("means"), py::arg("covs"), py::arg("R_gt"),
           py::arg("t_gt"), py::arg("quantile"), py::arg("epsilon"), py::arg("score") = py::none(),
           py::arg("rule") = "exact", py::arg("threads") = 0u,
           "PoseConformal scales c_R, c_t from M instances with true poses R_gt[M,3,3], t_gt[M,3].")
      .def_property_readonly("rotation", &PyPoseEstimator::rotation)
      .def_property_readonly("loss", &PyPoseEstimator::loss)
      .def_property_readonly("huber_delta", &PyPoseEstimator::huber_delta)
      .def_property_readonly("camera_K", &PyPoseEstimator::camera_K)
      .def_property_readonly("keypoints_3d_m", &PyPoseEstimator::keypoints_3d_m)
      .def("__len__", &PyPoseEstimator::size);

  m.def("pnp_batch", &pnp_batch, py::arg("x2d"), py::arg("x3d"), py::arg("K"), py::arg("cov") = py::none(),
        py::arg("weights") = py::none(), py::arg("loss") = "huber", py::arg("huber_delta") = 1.345,
        py::arg("quantile") = py::none(), py::arg("score") = py::none(), py::arg("region") = "unit",
        py::arg("pose_calibration") = py::none(), py::arg("rotation") = "tangent", py::arg("threads") = 0u,
        "PnP on raw correspondences with per-item or shared geometry: x2d[B,N,2], x3d[N,3]|[B,N,3], K[3,3]|[B,3,3], "
        "cov None|[B,N,2,2], weights None|[B,N] (W = weights * cov^-1). Always J_tangent[B,6,2N] and H_yy[B,6,6]; "
        "the pose regions too when quantile is given. The GIL is released.");
  m.def("gaussians_from_heatmaps", &gaussians_from_heatmaps, py::arg("heatmaps"), py::arg("stride") = 1.0,
        py::arg("offset") = 0.0, py::arg("pixel_variance") = 1.0 / 12.0,
        "(means[B,N,2], covs[B,N,2,2]) from heatmaps[B,N,H,W]: moments of max(h, 0), pixel (u, v) at "
        "stride * (column, row) + offset, plus pixel_variance (the quantization, 1/12) on the diagonal.");
  m.def("keypoint_regions", &keypoint_regions, py::arg("means"), py::arg("covs"), py::arg("quantile"),
        py::arg("score") = "mahalanobis", "Calibrated keypoint regions: dict center[B,N,2], shape[B,N,2,2], mean_radius_px[B].");
  m.def("keypoints_in_regions", &keypoints_in_regions, py::arg("centers"), py::arg("shapes"), py::arg("keypoints_gt"),
        "Membership of true keypoints: dict each[B,N], all[B] (eta_kpt's event).");
  m.def("pose_region_contains", &pose_region_contains, py::arg("result"), py::arg("R_gt"), py::arg("t_gt"),
        "Membership of true poses in the regions of an estimate() result: dict rotation[B], translation[B], pose[B].");
  m.def("mean_reprojection_error_px", &mean_reprojection_error_px, py::arg("camera_K"), py::arg("keypoints_3d_m"),
        py::arg("R"), py::arg("t"), py::arg("keypoints_2d_gt"), "Per instance, the Acc metric's error (inf for a failed pose).");
  m.def("method_metrics", &method_metrics, py::arg("accurate"), py::arg("kpt_covered"), py::arg("mean_radius_px"),
        py::arg("rot_inside"), py::arg("rot_volume"), py::arg("trans_inside"), py::arg("trans_volume"),
        py::arg("rot_inside_tangent") = py::none(), py::arg("microseconds") = py::none(),
        py::arg("tau_R") = cp::kTauRotationDeg3, py::arg("tau_t") = cp::kTauTranslationM3,
        "The paper's metrics (sec. 4.2) over instances: the keys of results.json.");
  m.def("binomial_interval", [](std::size_t k, std::size_t n, double confidence) {
        const cp::BinomialInterval ci = cp::binomial_interval(k, n, confidence);
        return py::make_tuple(ci.lower, ci.upper);
      }, py::arg("successes"), py::arg("n"), py::arg("confidence") = 0.95, "Clopper-Pearson interval (lower, upper).");
  m.attr("ACCURACY_THRESHOLD_PX") = cp::kAccuracyThresholdPx;
  m.attr("REGION_RULES") = py::make_tuple("unit", "linearized", "pose-conformal", "joint", "joint-product");
}
