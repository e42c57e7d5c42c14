// Array conversion for the bindings: every input becomes one C-contiguous float64 array (float32,
// integer and non-contiguous arrays are copied, never reinterpreted), checked for shape and NaN with
// the argument's name; errors are ValueError naming it.
#pragma once

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <cmath>
#include <limits>
#include <sstream>
#include <string>
#include <vector>

#include <Eigen/Core>

#include <conformal_pose/keypoints/keypoint_gaussian.hpp>
#include <conformal_pose/pipeline/batch.hpp>

namespace cp_py {

namespace py = pybind11;
namespace cp = conformal_pose;

using Array = py::array_t<double, py::array::c_style | py::array::forcecast>;

inline constexpr double kInf = std::numeric_limits<double>::infinity();

[[noreturn]] inline void value_error(const std::string& what) { throw py::value_error(what); }

inline std::string shape_string(const py::array& a) {
  std::ostringstream s;
  s << "(";
  for (py::ssize_t d = 0; d < a.ndim(); ++d) s << (d ? ", " : "") << a.shape(d);
  if (a.ndim() == 1) s << ",";
  s << ")";
  return s.str();
}

/// `obj` as a C-contiguous float64 array of `ndim` dimensions (a copy unless it already is one).
/// Refuses non-numeric dtypes (complex, object, strings, and bool unless `flags`: an array of events
/// such as method_metrics' `accurate`): those would be misread, not converted.
inline Array as_array(const py::handle& obj, const char* name, int ndim, bool flags = false) {
  if (obj.is_none()) value_error(std::string(name) + ": expected an array, got None");
  py::array raw = py::array::ensure(obj);
  if (!raw) value_error(std::string(name) + ": expected a numeric array");
  const char kind = raw.dtype().kind();
  if (kind != 'f' && kind != 'i' && kind != 'u' && !(flags && kind == 'b'))
    value_error(std::string(name) + ": expected a real floating-point or integer array, got dtype " +
                std::string(py::str(raw.dtype())));
  if (raw.ndim() != ndim)
    value_error(std::string(name) + ": expected " + std::to_string(ndim) + " dimensions, got shape " + shape_string(raw));
  Array a = Array::ensure(raw);
  if (!a) value_error(std::string(name) + ": cannot be converted to float64");
  return a;
}

/// Checks a.shape(d) == want[d] for want[d] >= 0; `dims` names the dimensions for the message.
inline void check_shape(const Array& a, const char* name, const std::vector<py::ssize_t>& want, const char* dims) {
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
inline void check_finite(const Array& a, const char* name, bool allow_inf = false) {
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

inline py::array_t<double> new_array(const std::vector<py::ssize_t>& shape) { return py::array_t<double>(shape); }

/// Predictions of M instances: means [M,N,2], covs [M,N,2,2] (N from the estimator when n >= 0).
struct PredictionArrays {
  Array means, covs;
  py::ssize_t B = 0, N = 0;
  cp::PredictionBatch view() const {
    return {static_cast<std::size_t>(B), static_cast<std::size_t>(N), means.data(), covs.data()};
  }
  /// Instance i's keypoint k; ValueError "covs[i][k]: ..." when its covariance is not SPD.
  cp::KeypointGaussian<double> gaussian(py::ssize_t i, py::ssize_t k) const {
    const py::ssize_t o = i * N + k;
    const double* m = means.data() + 2 * o;
    const double* c = covs.data() + 4 * o;
    Eigen::Matrix2d cov;
    cov << c[0], c[1], c[2], c[3];
    try {
      return cp::KeypointGaussian<double>(Eigen::Vector2d(m[0], m[1]), cov);
    } catch (const std::exception& e) {
      value_error("covs[" + std::to_string(i) + "][" + std::to_string(k) + "]: " + e.what());
    }
  }
};

inline PredictionArrays prediction_arrays(const py::handle& means, const py::handle& covs, py::ssize_t n, const char* n_from) {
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

}  // namespace cp_py
