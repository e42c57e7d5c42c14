// The Python module conformal_pose._core (pybind11 + numpy): the names and keys of the docs' Python
// chapter. Registration only; each concern is its own file (bindings.hpp). Every array argument is
// converted once to a C-contiguous float64 array and checked with its name; the batches run on the
// C++ pool with the GIL released.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <tuple>

#include <conformal_pose/core/common.hpp>
#include <conformal_pose/core/kernel_isa.hpp>
#include <conformal_pose/core/names.hpp>
#include <conformal_pose/core/version.hpp>
#include <conformal_pose/metrics/metrics.hpp>
#include <conformal_pose/pipeline/front_end.hpp>

#include "bindings.hpp"
#include "options.hpp"

namespace py = pybind11;
namespace cp = conformal_pose;

PYBIND11_MODULE(_core, m) {
  m.doc() = "conformal_pose: deterministic 6D pose confidence regions with conformal coverage (C++ core)";
  // Misuse reported by the C++ core (conformal_pose::invalid_argument) arrives as ValueError.
  py::register_exception<cp::invalid_argument>(m, "InvalidArgument", PyExc_ValueError)
      .attr("__doc__") = "Misuse (a bad name, shape or value) reported by the C++ core; a ValueError.";
  cp_py::check_loss_parameter_names();
  cp_py::bind_symmetry(m);  // first: the others take a SymmetryGroup argument
  cp_py::bind_calibration(m);
  cp_py::bind_estimator(m);
  cp_py::bind_pnp_batch(m);
  cp_py::bind_metrics(m);
  cp_py::bind_picture(m);

  m.attr("ACCURACY_THRESHOLD_PX") = cp::kAccuracyThresholdPx;
  // The names each choice takes: the library's lists (pipeline/front_end.hpp), as the CLI's.
  m.attr("REGION_RULES") = py::tuple(py::cast(cp::enum_name_list<cp::RegionRule>()));
  m.attr("QUANTILE_RULES") = py::tuple(py::cast(cp::enum_name_list<cp::QuantileRule>()));
  m.attr("SCORES") = py::tuple(py::cast(cp::type_name_list<cp::BuiltinScores>()));
  m.attr("ROTATIONS") = py::tuple(py::cast(cp::type_name_list<cp::BuiltinCharts>()));
  m.attr("LOSSES") = py::tuple(py::cast(cp::type_name_list<cp::BuiltinLosses>()));
  m.attr("KERNEL_ISAS") = py::tuple(py::cast(cp::enum_name_list<cp::KernelIsa>()));
  m.def("kernel_isa", [] { return std::string(cp::to_string(cp::kernel_isa())); },
        "The per-keypoint kernel the next linearization runs, one of KERNEL_ISAS: 'avx2' (the AVX2 copy,\n"
        "on CPUs with AVX2), 'avx2+fma' (a build with CONFORMAL_POSE_FAST_MATH on CPUs with FMA) or\n"
        "'baseline' (the build's own).");
  m.def("limit_kernel_isa",
        [](const std::string& cap) {
          return std::string(cp::to_string(cp::limit_kernel_isa(cp::from_string<cp::KernelIsa>(cap, "cap"))));
        },
        py::arg("cap"),
        "Caps the kernel for the whole process, all threads: 'baseline' gives the bits of any x86-64 CPU,\n"
        "'avx2' the exact copies of a fast-math build, 'avx2+fma' (the default cap) whatever the build\n"
        "and CPU run. Returns the previous cap; a name not in KERNEL_ISAS raises ValueError.");
  m.attr("__version__") = cp::kVersion;
  {
    py::dict parameter_of, defaults;  // loss -> its keyword argument; keyword argument -> the loss's default
    for (const cp::LossParameterSpec& p : cp::loss_parameter_specs("_")) {
      parameter_of[p.loss] = p.key;
      defaults[p.key.c_str()] = p.default_value;
    }
    m.attr("LOSS_PARAMETERS") = parameter_of;
    m.attr("LOSS_PARAMETER_DEFAULTS") = defaults;
  }
}
