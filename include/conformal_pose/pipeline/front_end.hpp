/// @file
/// One front end for the CLI, Python and yours: the built-in choices by name, and a pose
/// calibration as a flat list of named numbers.
///
/// - with_score / with_chart / with_loss call your function with the type a name stands for
///   (BuiltinScores, BuiltinCharts, BuiltinLosses); from_string<RegionRule> and
///   from_string<QuantileRule> (core/names.hpp) read the enums. A bad name is an invalid_argument
///   that names the front end's key and lists the choices.
/// - pose_calibration_fields() is the one description of what calibrate_pose_scales gives the
///   region rules, key by key; region_options() reads a rule's scales back through a lookup of
///   those keys. The CLI writes and reads them as JSON, Python as a dict and as attributes, so the
///   two agree on every key, default and error.
/// JSON-free: a front end parses its own format.
///
/// Read next: `pipeline/deterministic_region.hpp` (what the chosen types configure) and
/// `core/names.hpp` (the name tables these build on).
#pragma once

#include <cmath>
#include <cstddef>
#include <functional>
#include <tuple>
#include <limits>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "conformal_pose/calibration/conformal_quantile.hpp"
#include "conformal_pose/calibration/pose_scale_calibration.hpp"
#include "conformal_pose/core/common.hpp"
#include "conformal_pose/core/names.hpp"
#include "conformal_pose/objective/losses.hpp"
#include "conformal_pose/propagation/pose_region.hpp"
#include "conformal_pose/rotation/parameterization.hpp"
#include "conformal_pose/scores/nonconformity_scores.hpp"

namespace conformal_pose {

/// Calls f(Score{}) for the built-in score named `name`; `what` names the front end's key in the error.
/// @param name a BuiltinScores name (see type_choices<BuiltinScores>()).
/// @param what the front end's option or key, used only in the error message.
/// @param f callable taking any built-in score tag by value; every instantiation must return the
///   same type.
/// @return f(Score{}).
/// @throws invalid_argument for an unknown name, listing the choices.
template <class F>
auto with_score(std::string_view name, std::string_view what, F&& f) {
  return with_named_type<BuiltinScores>(name, what, f);
}

/// Calls f(Chart{}) for the built-in rotation chart named `name`.
/// @param name a BuiltinCharts name (see type_choices<BuiltinCharts>()).
/// @param what the front end's option or key, used only in the error message.
/// @param f callable taking Tangent{}, EulerZYX{} or AxisAngle{}; one return type for all.
/// @return f(Chart{}).
/// @throws invalid_argument for an unknown name, listing the choices.
template <class F>
auto with_chart(std::string_view name, std::string_view what, F&& f) {
  return with_named_type<BuiltinCharts>(name, what, f);
}

/// The front-end name of a loss's parameter, "<loss>-<parameter>" (sep "-") or "<loss>_<parameter>"
/// (sep "_"); empty for a loss without one.
/// @tparam Loss a loss type with `name` and `parameter` (nullptr when it takes none).
/// @param sep separator between the loss's and the parameter's names.
/// @return e.g. "huber-delta"; empty when Loss::parameter is nullptr.
template <class Loss>
std::string loss_parameter_key(const char* sep) {
  if constexpr (Loss::parameter == nullptr) {
    (void)sep;
    return std::string();
  } else {
    return std::string(Loss::name) + sep + Loss::parameter;
  }
}

/// Calls f(loss) with the built-in loss named `name` (`what`: the front end's key for it), built
/// from `parameter` (std::nullopt: the loss's default). Errors are invalid_argument naming the key:
/// a parameter for a loss that has none names `what`; one outside the loss's domain names the
/// parameter's key "<prefix><loss><sep><parameter>" (see loss_parameter).
/// @param name a BuiltinLosses name.
/// @param what the front end's key for the loss, used in errors.
/// @param parameter the loss's parameter (e.g. Huber's delta), or std::nullopt for its default.
/// @param prefix put before the parameter's key in errors (e.g. "--").
/// @param sep separator inside the parameter's key ("-" or "_").
/// @param f callable taking any built-in loss by value; one return type for all.
/// @return f(loss).
/// @throws invalid_argument for an unknown name, a parameter for a loss without one, or a value
///   the loss's constructor rejects.
template <class F>
auto with_loss(std::string_view name, std::string_view what, std::optional<double> parameter, const std::string& prefix,
               const char* sep, F&& f) {
  return with_named_type<BuiltinLosses>(name, what, [&](auto tag) {
    using Loss = decltype(tag);
    if constexpr (Loss::parameter == nullptr) {
      if (parameter) throw invalid_argument(std::string(what) + ": the " + Loss::name + " loss takes no parameter");
      return f(Loss{});
    } else {
      if (!parameter) return f(Loss{});
      const Loss loss = [&] {
        try {
          return Loss(*parameter);
        } catch (const invalid_argument& e) {
          throw invalid_argument(prefix + loss_parameter_key<Loss>(sep) + ": " + e.what());
        }
      }();
      return f(loss);
    }
  });
}

/// The parameter a front end was given for loss `name`, from its value per parameter key
/// (`given(key)`: nullopt when not given): the chosen loss's own, or nullopt. A value given for
/// another loss's parameter is an invalid_argument naming that key ("KEY: only with loss LOSS").
/// Keys are "<prefix><loss><sep><parameter>", e.g. "--huber-delta" or "huber_delta".
/// @tparam Given callable as given(const std::string& key) -> std::optional<double>.
/// @param name the chosen loss's name (not checked here: with_loss does).
/// @param prefix prepended to every key (e.g. "--" for the CLI, "" for Python).
/// @param sep separator inside the keys ("-" or "_").
/// @param given the front end's lookup of a parameter key.
/// @return the value given for the chosen loss's parameter, or std::nullopt.
/// @throws invalid_argument when a value is given for another loss's parameter.
template <class Given>
std::optional<double> loss_parameter(std::string_view name, const std::string& prefix, const char* sep, const Given& given) {
  std::optional<double> out;
  std::apply([&](auto... tags) {
    const auto one = [&](auto tag) {
      using Loss = decltype(tag);
      const std::string key = loss_parameter_key<Loss>(sep);
      if (key.empty()) return;
      const std::optional<double> v = given(prefix + key);
      if (!v) return;
      if (name != Loss::name)
        throw invalid_argument(prefix + key + ": only with loss " + Loss::name + " (the loss is " + std::string(name) + ")");
      out = v;
    };
    (one(tags), ...);
  }, BuiltinLosses{});
  return out;
}

/// A built-in loss's parameter as the front ends offer it.
struct LossParameterSpec {
  const char* loss;       ///< Loss::name
  const char* parameter;  ///< Loss::parameter ("delta" for Huber)
  std::string key;        ///< "<loss><sep><parameter>": "huber-delta" (sep "-") or "huber_delta" (sep "_")
  double default_value;   ///< the loss's default parameter
};

/// Every built-in loss that takes a parameter, in BuiltinLosses order: the one list the front ends'
/// options, usage texts and Python's LOSS_PARAMETERS are written from.
/// @param sep separator inside the keys ("-" or "_").
/// @return one spec per parameterised loss, e.g. {"huber", "delta", "huber-delta", 1.345}.
inline std::vector<LossParameterSpec> loss_parameter_specs(const char* sep) {
  std::vector<LossParameterSpec> out;
  std::apply([&](auto... tags) {
    const auto one = [&](auto tag) {
      using Loss = decltype(tag);
      if constexpr (Loss::parameter != nullptr)
        out.push_back({Loss::name, Loss::parameter, loss_parameter_key<Loss>(sep), Loss{}.parameter_value()});
    };
    (one(tags), ...);
  }, BuiltinLosses{});
  return out;
}

/// What one entry of a pose calibration holds.
enum class FieldKind {
  Scale,  ///< a positive number, +inf where the quantile is not finite (JSON null, Python inf)
  Pair,   ///< two numbers [rotation, translation]; each a Scale (+inf allowed) unless the key says otherwise
  Count,  ///< a non-negative integer
  Flag,   ///< true or false
  Number, ///< a finite number
};

/// One entry of a pose calibration as the front ends write and read it.
struct CalibrationField {
  const char* key;           ///< the CLI's JSON key, Python's dict key and attribute name
  FieldKind kind;             ///< how `values` are written and checked
  std::vector<double> values;  ///< one value (two for Pair); a Flag is 0 or 1
  const char* doc;           ///< what it is, with its unit
};

/// The pose calibration `cal` entry by entry, in the order the CLI's calibrate-pose writes them.
/// The region rules read rotation_scale and translation_scale (PoseConformal), joint_scale and
/// joint_block_weights (Joint: c was calibrated with those weights, so neither goes without the
/// other) and joint_product_scales (JointProduct).
/// @param cal a calibration from calibrate_pose_scales.
/// @return the entries, in the CLI's order; scales that are not finite are +inf.
inline std::vector<CalibrationField> pose_calibration_fields(const PoseScaleCalibration& cal) {
  const double inf = std::numeric_limits<double>::infinity();
  const auto scale = [inf](bool finite, double v) { return finite && std::isfinite(v) ? v : inf; };
  return {
      {"epsilon", FieldKind::Number, {cal.epsilon}, "the error rate eps the scales were calibrated for"},
      {"n", FieldKind::Count, {double(cal.n)}, "calibration instances"},
      {"rotation_scale", FieldKind::Scale, {scale(cal.rotation.finite, cal.scales.rotation)},
       "PoseConformal's c_R (multiplies the rotation block's Sigma; unitless)"},
      {"translation_scale", FieldKind::Scale, {scale(cal.translation.finite, cal.scales.translation)},
       "PoseConformal's c_t (multiplies the translation block's Sigma; unitless)"},
      {"finite", FieldKind::Flag, {cal.finite ? 1.0 : 0.0}, "both PoseConformal scales are finite"},
      {"joint_scale", FieldKind::Scale, {scale(cal.joint.finite, cal.joint.parameters.scale)},
       "Joint's c (the 6-D ellipsoid's squared radius; unitless)"},
      {"joint_block_weights", FieldKind::Pair, {cal.joint.parameters.rotation_weight, cal.joint.parameters.translation_weight},
       "Joint's block weights [w_R, w_t], fitted with c (positive and finite)"},
      {"joint_finite", FieldKind::Flag, {cal.joint.finite ? 1.0 : 0.0}, "the Joint scale is finite"},
      {"joint_product_scales", FieldKind::Pair,
       {scale(cal.joint_product.finite, cal.joint_product.scales.rotation),
        scale(cal.joint_product.finite, cal.joint_product.scales.translation)},
       "JointProduct's [c m_R, c m_t] (unitless)"},
      {"joint_product_finite", FieldKind::Flag, {cal.joint_product.finite ? 1.0 : 0.0},
       "the JointProduct scales are finite"},
      {"failed_instances", FieldKind::Count, {double(cal.invalid)},
       "calibration instances on which the pipeline failed (scored +inf)"},
  };
}

/// The names of the region rules that read a pose calibration (is_calibrated), in table order.
/// @return {"pose-conformal", "joint", "joint-product"}.
inline std::vector<std::string> calibrated_rule_names() {
  std::vector<std::string> out;
  for (const auto& e : enum_names(RegionRule{}))
    if (is_calibrated(e.value)) out.emplace_back(e.name);
  return out;
}

/// A pose calibration holds in the chart it was calibrated in only: invalid_argument unless
/// `calibrated_for` (its "rotation" entry; empty when it has none) is empty or `chart`.
/// @param calibrated_for the chart name stored with the calibration, or empty.
/// @param chart the chart name the regions are asked in.
/// @throws invalid_argument when both are given and differ.
inline void check_calibration_chart(std::string_view calibrated_for, std::string_view chart) {
  if (!calibrated_for.empty() && calibrated_for != chart)
    throw invalid_argument("rotation: calibrated for '" + std::string(calibrated_for) + "', not '" + std::string(chart) +
                           "' (calibrate-pose again with that chart)");
}

/// The keys a region rule reads from a pose calibration (empty for Unit and Linearized).
/// @param rule the region rule.
/// @return keys of pose_calibration_fields(), static strings.
inline std::vector<const char*> calibration_keys(RegionRule rule) {
  switch (rule) {
    case RegionRule::PoseConformal: return {"rotation_scale", "translation_scale"};
    case RegionRule::Joint: return {"joint_scale", "joint_block_weights"};
    case RegionRule::JointProduct: return {"joint_product_scales"};
    case RegionRule::Unit:
    case RegionRule::Linearized: break;
  }
  return {};
}

/// A front end's view of one pose calibration: the values stored under `key` (+inf for its null),
/// or std::nullopt when the key is absent. The front end throws for a value of the wrong type.
using CalibrationLookup = std::function<std::optional<std::vector<double>>(const char* key)>;

/// The region options of `rule` with the scales it reads through `lookup` (see calibration_keys).
/// Errors are invalid_argument naming the key: "KEY: missing (calibrate-pose writes it) ...",
/// "KEY: expected two numbers", "KEY: must be positive (+inf allowed), got X" (a scale) or "KEY: must
/// be positive and finite, got X" (the Joint block weights).
/// @param rule the region rule; Unit and Linearized read nothing.
/// @param lookup the front end's access to the stored calibration.
/// @return options with `rule` and its scales set, checked by check_pose_region_options.
/// @throws invalid_argument for a missing key or a bad value, naming the key.
inline PoseRegionOptions region_options(RegionRule rule, const CalibrationLookup& lookup) {
  PoseRegionOptions o;
  o.rule = rule;
  enum Domain { ScaleOrInf, PositiveFinite };
  const auto get = [&](const char* key, std::size_t size, Domain domain) {
    const std::optional<std::vector<double>> v = lookup(key);
    if (!v) throw invalid_argument(std::string(key) + ": missing (calibrate-pose writes it) for region rule " + to_string(rule));
    if (v->size() != size)
      throw invalid_argument(std::string(key) + (size == 1 ? ": expected a number" : ": expected two numbers"));
    for (double x : *v)
      if (!(x > 0.0) || (domain == PositiveFinite && !std::isfinite(x)))
        throw invalid_argument(std::string(key) +
                               (domain == PositiveFinite ? ": must be positive and finite, got " : ": must be positive (+inf allowed), got ") +
                               detail::to_string(x));
    return *v;
  };
  switch (rule) {
    case RegionRule::PoseConformal:
      o.scales = {get("rotation_scale", 1, ScaleOrInf)[0], get("translation_scale", 1, ScaleOrInf)[0]};
      break;
    case RegionRule::Joint: {
      const std::vector<double> w = get("joint_block_weights", 2, PositiveFinite);
      o.joint_scale = {get("joint_scale", 1, ScaleOrInf)[0], w[0], w[1]};
      break;
    }
    case RegionRule::JointProduct: {
      const std::vector<double> s = get("joint_product_scales", 2, ScaleOrInf);
      o.joint_product_scales = {s[0], s[1]};
      break;
    }
    case RegionRule::Unit:
    case RegionRule::Linearized: break;
  }
  check_pose_region_options(o);
  return o;
}

}  // namespace conformal_pose
