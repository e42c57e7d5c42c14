// calibrate_keypoints and the calibration objects' Python classes.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <string>
#include <vector>

#include <conformal_pose/calibration/conformal_quantile.hpp>
#include <conformal_pose/calibration/keypoint_calibrator.hpp>
#include <conformal_pose/scores/nonconformity_scores.hpp>

#include "bindings.hpp"
#include "calibration.hpp"
#include "options.hpp"
#include "symmetry.hpp"
#include "typing.hpp"

namespace cp_py {

namespace {

ConformalQuantile calibrate_keypoints(const ArrayLike& means, const ArrayLike& covs, const ArrayLike& gt,
                                        double epsilon, const std::string& score, const std::string& rule) {
  check_epsilon_arg(epsilon);
  const cp::QuantileRule r = rule_from(rule);
  PredictionArrays p = prediction_arrays(means, covs, -1, "");
  if (p.B < 1) value_error("means: empty calibration set (M = 0)");
  const EquivalentKeypoints g = equivalent_keypoints_arg(gt, "keypoints_gt", p.B, p.N);
  return with_score(score, [&](auto tag) {
    using Score = decltype(tag);
    // The library's calibrator: with equivalents, each score is the min over them (rotation/symmetry.hpp).
    std::vector<cp::CalibrationInstance<double>> instances(static_cast<std::size_t>(p.B));
    for (py::ssize_t i = 0; i < p.B; ++i) {
      cp::CalibrationInstance<double>& c = instances[static_cast<std::size_t>(i)];
      c.predictions.resize(static_cast<std::size_t>(p.N));
      for (py::ssize_t k = 0; k < p.N; ++k) c.predictions[static_cast<std::size_t>(k)] = p.gaussian(i, k);
      c.keypoints_gt = g.set(i, 0);
      for (py::ssize_t e = 1; e < g.G; ++e)
        if (g.visible(i, e)) c.keypoints_gt_equivalents.push_back(g.set(i, e));
    }
    const std::vector<double> s = cp::KeypointCalibrator<Score>(epsilon, r).scores(instances);
    const cp::ConformalQuantile<double> q = cp::conformal_quantile(s, epsilon, r);
    ConformalQuantile out;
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

}  // namespace

void bind_calibration(py::module_& m) {
  py::class_<ConformalQuantile>(m, "ConformalQuantile",
                                 "calibrate_keypoints' result: the conformal quantile of M instance scores, with "
                                 "its rank and the coverage band it gives. Made by the library only.")
      .def_readonly("epsilon", &ConformalQuantile::epsilon, "the error rate eps in (0, 1)")
      .def_readonly("score", &ConformalQuantile::score, "the nonconformity score, one of SCORES")
      .def_readonly("rule", &ConformalQuantile::rule, "the rank rule, one of QUANTILE_RULES")
      .def_readonly("n", &ConformalQuantile::n, "calibration instances M")
      .def_readonly("rank", &ConformalQuantile::rank, "1-based ascending rank of the chosen score; n + 1 when infinite")
      .def_readonly("quantile", &ConformalQuantile::quantile, "the conformal quantile; inf when not finite")
      .def_readonly("finite", &ConformalQuantile::finite, "whether the quantile is finite (rank <= n)")
      .def_readonly("coverage_lower", &ConformalQuantile::coverage_lower, "P(covered) >= this (1 - eps)")
      .def_readonly("coverage_upper", &ConformalQuantile::coverage_upper,
                    "P(covered) < this for continuous scores (exact rule: 1 - eps + 1/(n+1))")
      .def_readonly("scores", &ConformalQuantile::scores, "the M instance scores, input order")
      .def("__repr__", [](const ConformalQuantile& c) {
        return "ConformalQuantile(n=" + std::to_string(c.n) + ", rank=" + std::to_string(c.rank) +
               ", quantile=" + std::to_string(c.quantile) + ", score='" + c.score + "', epsilon=" + std::to_string(c.epsilon) + ")";
      });

  // Attributes and as_dict() from the library's one description of a pose calibration: the keys of
  // the CLI's calibrate-pose file, so either can be passed as pose_calibration.
  py::class_<PoseScaleCalibration> pose_calibration(
      m, "PoseScaleCalibration",
      "PoseEstimator.calibrate_pose's result: the scales of the calibrated region rules, with the chart and score "
      "they hold for. Pass it (or as_dict(), or the CLI's calibrate-pose file) as pose_calibration. Made by the "
      "library only.");
  for (const cp::CalibrationField& f : cp::pose_calibration_fields(cp::PoseScaleCalibration{})) {
    const std::string key = f.key;
    pose_calibration.def_property_readonly(f.key, [key](const PoseScaleCalibration& c) { return field_value(c.field(key)); }, f.doc);
  }
  pose_calibration.def_readonly("rotation", &PoseScaleCalibration::rotation, "the rotation chart the scales hold in")
      .def_readonly("score", &PoseScaleCalibration::score, "the keypoint score of the quantile they were calibrated with")
      .def("as_dict", [](const PoseScaleCalibration& c) {
        py::dict d;
        for (const cp::CalibrationField& f : c.fields) d[f.key] = field_value(f);
        d["rotation"] = c.rotation;
        d["score"] = c.score;
        return PoseCalibrationDict(std::move(d));
      }, "the entries as a dict with the keys (and values, inf for null) of conformal-pose calibrate-pose's file")
      .def("__repr__", [](const PoseScaleCalibration& c) {
        return "PoseScaleCalibration(n=" + std::to_string(static_cast<std::size_t>(c.field("n").values[0])) +
               ", rotation_scale=" + std::to_string(c.field("rotation_scale").values[0]) +
               ", translation_scale=" + std::to_string(c.field("translation_scale").values[0]) + ", rotation='" +
               c.rotation + "')";
      });


  m.def("calibrate_keypoints", &calibrate_keypoints, py::arg("means"), py::arg("covs"), py::arg("keypoints_gt"),
        py::arg("epsilon"), py::arg("score") = "mahalanobis", py::arg("rule") = "exact",
        "Conformal keypoint quantile from a calibration set: means[M,N,2], covs[M,N,2,2], keypoints_gt[M,N,2], or "
        "[M,G,N,2] for a symmetric object (SymmetryGroup.project_keypoints; each score the min over the equivalents).");

}

}  // namespace cp_py
