// The Python types of the bindings' arguments and results, as help() and the docstrings' signatures
// show them: each is a py::object (or py::dict) that accepts what it did before (the argument is
// still converted and checked by arrays.hpp and options.hpp, which name it in their errors) and
// carries the name that conformal_pose/_core.pyi uses for it.
#pragma once

#include <pybind11/pybind11.h>

namespace cp_py {

namespace py = pybind11;

inline bool any_object(PyObject*) { return true; }

// An argument of any Python type, named for the signature only.
#define CP_PY_TYPED_OBJECT(Name) \
  class Name : public py::object { \
   public: \
    PYBIND11_OBJECT_DEFAULT(Name, py::object, any_object) \
  }
// A result dict, named after its TypedDict (conformal_pose/_types.py).
#define CP_PY_TYPED_DICT(Name) \
  class Name : public py::dict { \
   public: \
    PYBIND11_OBJECT_DEFAULT(Name, py::dict, PyDict_Check) \
  }

CP_PY_TYPED_OBJECT(ArrayLike);
CP_PY_TYPED_OBJECT(OptionalArrayLike);
CP_PY_TYPED_OBJECT(OptionalFloat);
CP_PY_TYPED_OBJECT(OptionalStr);
CP_PY_TYPED_OBJECT(OptionalBool);
CP_PY_TYPED_OBJECT(QuantileArg);
CP_PY_TYPED_OBJECT(OptionalQuantileArg);
CP_PY_TYPED_OBJECT(PoseCalibrationArg);
CP_PY_TYPED_OBJECT(OptionalSymmetryGroup);
CP_PY_TYPED_OBJECT(OptionalStrList);
CP_PY_TYPED_DICT(PoseResult);
CP_PY_TYPED_DICT(KeypointRegionsResult);
CP_PY_TYPED_DICT(KeypointsInRegionsResult);
CP_PY_TYPED_DICT(PoseContainsResult);
CP_PY_TYPED_DICT(MethodMetricsResult);
CP_PY_TYPED_DICT(PoseCalibrationDict);
CP_PY_TYPED_DICT(PoseErrorsResult);
CP_PY_TYPED_DICT(PnpGradients);

#undef CP_PY_TYPED_OBJECT
#undef CP_PY_TYPED_DICT

}  // namespace cp_py

namespace pybind11::detail {

#define CP_PY_TYPE_NAME(Name, python_name) \
  template <> \
  struct handle_type_name<cp_py::Name> { \
    static constexpr auto name = const_name(python_name); \
  }
CP_PY_TYPE_NAME(ArrayLike, "numpy.typing.ArrayLike");
CP_PY_TYPE_NAME(OptionalArrayLike, "Optional[numpy.typing.ArrayLike]");
CP_PY_TYPE_NAME(OptionalFloat, "Optional[float]");
CP_PY_TYPE_NAME(OptionalStr, "Optional[str]");
CP_PY_TYPE_NAME(OptionalBool, "Optional[bool]");
CP_PY_TYPE_NAME(QuantileArg, "Union[float, conformal_pose.ConformalQuantile]");
CP_PY_TYPE_NAME(OptionalQuantileArg, "Optional[Union[float, conformal_pose.ConformalQuantile]]");
CP_PY_TYPE_NAME(PoseCalibrationArg, "Optional[Union[conformal_pose.PoseScaleCalibration, Mapping[str, Any]]]");
CP_PY_TYPE_NAME(OptionalSymmetryGroup, "Optional[conformal_pose.SymmetryGroup]");
CP_PY_TYPE_NAME(OptionalStrList, "Optional[Sequence[str]]");
CP_PY_TYPE_NAME(PoseResult, "conformal_pose.PoseResult");
CP_PY_TYPE_NAME(KeypointRegionsResult, "conformal_pose.KeypointRegionsResult");
CP_PY_TYPE_NAME(KeypointsInRegionsResult, "conformal_pose.KeypointsInRegionsResult");
CP_PY_TYPE_NAME(PoseContainsResult, "conformal_pose.PoseContainsResult");
CP_PY_TYPE_NAME(MethodMetricsResult, "conformal_pose.MethodMetricsResult");
CP_PY_TYPE_NAME(PoseCalibrationDict, "conformal_pose.PoseCalibrationDict");
CP_PY_TYPE_NAME(PoseErrorsResult, "conformal_pose.PoseErrorsResult");
CP_PY_TYPE_NAME(PnpGradients, "conformal_pose.PnpGradients");
#undef CP_PY_TYPE_NAME

}  // namespace pybind11::detail
