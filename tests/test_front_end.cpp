// Tests for core/names.hpp and pipeline/front_end.hpp: the names of every choice, the dispatch from
// a name to its type, and a pose calibration written as fields and read back by region_options.
#include <algorithm>
#include <limits>
#include <map>
#include <optional>
#include <set>
#include <string>
#include <type_traits>
#include <vector>

#include "conformal_pose/pipeline/front_end.hpp"
#include "test_util.hpp"

using namespace conformal_pose;

namespace {

template <class E>
void check_enum_round_trip(const std::vector<E>& all) {
  const std::vector<std::string> names = enum_name_list<E>();
  REQUIRE(names.size() == all.size());
  std::set<std::string> unique(names.begin(), names.end());
  CHECK(unique.size() == names.size());
  for (E v : all) {
    INFO(to_string(v));
    CHECK(from_string<E>(to_string(v), "what") == v);
  }
}

/// A lookup over `fields` the way a front end reads its file back (a missing key: nullopt).
CalibrationLookup lookup_of(const std::vector<CalibrationField>& fields, const std::string& drop = "") {
  return [fields, drop](const char* key) -> std::optional<std::vector<double>> {
    if (key == drop) return std::nullopt;
    for (const CalibrationField& f : fields)
      if (std::string(f.key) == key) return f.values;
    return std::nullopt;
  };
}

PoseScaleCalibration some_calibration() {
  PoseScaleCalibration c;
  c.epsilon = 0.2;
  c.n = 40;
  c.rotation.finite = true;
  c.translation.finite = false;
  c.scales = {3.5, 7.25};
  c.finite = false;
  c.invalid = 2;
  c.joint.finite = true;
  c.joint.parameters = {11.0, 0.75, 1.5};
  c.joint_product.finite = true;
  c.joint_product.scales = {4.0, 5.0};
  return c;
}

}  // namespace

TEST_CASE("enum names: one table per enum, to_string and from_string invert each other", "[front_end]") {
  check_enum_round_trip<RegionRule>(
      {RegionRule::Unit, RegionRule::Linearized, RegionRule::PoseConformal, RegionRule::Joint, RegionRule::JointProduct});
  check_enum_round_trip<QuantileRule>({QuantileRule::Exact, QuantileRule::Paper});
  CHECK(enum_choices<RegionRule>() == "unit|linearized|pose-conformal|joint|joint-product");
  CHECK(enum_choices<QuantileRule>(", ") == "exact, paper");
  CHECK(std::string(to_string(static_cast<RegionRule>(99))) == "unknown");
  CHECK_THROWS_WITH(from_string<RegionRule>("Joint", "--region"),
                    "--region: 'Joint' is not one of unit|linearized|pose-conformal|joint|joint-product");
  CHECK_THROWS_AS(from_string<QuantileRule>("", "rule"), invalid_argument);
  // which rules read a pose calibration, and which keys
  CHECK_FALSE(is_calibrated(RegionRule::Unit));
  CHECK_FALSE(is_calibrated(RegionRule::Linearized));
  CHECK(is_calibrated(RegionRule::PoseConformal));
  CHECK(is_calibrated(RegionRule::Joint));
  CHECK(is_calibrated(RegionRule::JointProduct));
  CHECK(calibrated_rule_names() == std::vector<std::string>{"pose-conformal", "joint", "joint-product"});
  for (const auto& e : enum_names(RegionRule{})) CHECK(calibration_keys(e.value).empty() == !is_calibrated(e.value));
}

TEST_CASE("type families: the built-in scores, charts and losses by name", "[front_end]") {
  CHECK(type_choices<BuiltinScores>() == "paper-det|scale|mahalanobis|euclidean");
  CHECK(type_choices<BuiltinCharts>() == "tangent|euler-zyx|axis-angle");
  CHECK(type_choices<BuiltinLosses>() == "huber|quadratic|cauchy");
  for (const std::string& name : type_name_list<BuiltinScores>())
    CHECK(with_score(name, "score", [](auto s) { return std::string(decltype(s)::name); }) == name);
  for (const std::string& name : type_name_list<BuiltinCharts>())
    CHECK(with_chart(name, "rotation", [](auto c) { return std::string(decltype(c)::name); }) == name);
  CHECK(with_score("scale", "score", [](auto s) { return std::is_same<decltype(s), ScaleNormalizedScore>::value; }));
  CHECK(with_chart("euler-zyx", "rotation", [](auto c) { return std::is_same<decltype(c), EulerZYX>::value; }));
  CHECK_THROWS_WITH(with_score("maha", "--score", [](auto) { return 0; }),
                    "--score: 'maha' is not one of paper-det|scale|mahalanobis|euclidean");
  CHECK_THROWS_WITH(with_chart("quaternion", "rotation", [](auto) { return 0; }),
                    "rotation: 'quaternion' is not one of tangent|euler-zyx|axis-angle");
  // a void-returning function
  int calls = 0;
  with_chart("tangent", "rotation", [&](auto) { ++calls; });
  CHECK(calls == 1);
}

TEST_CASE("losses: the parameter by name, defaults, misuse named by the front end's key", "[front_end]") {
  const std::vector<LossParameterSpec> dashed = loss_parameter_specs("-"), snake = loss_parameter_specs("_");
  REQUIRE(dashed.size() == 2);
  REQUIRE(snake.size() == 2);
  CHECK(std::string(dashed[0].loss) == "huber");
  CHECK(std::string(dashed[0].parameter) == "delta");
  CHECK(dashed[0].key == "huber-delta");
  CHECK(snake[0].key == "huber_delta");
  CHECK(dashed[0].default_value == 1.345);
  CHECK(std::string(dashed[1].loss) == "cauchy");
  CHECK(dashed[1].key == "cauchy-scale");
  CHECK(snake[1].key == "cauchy_scale");
  CHECK(dashed[1].default_value == 2.0);
  const auto param = [](auto loss) {
    using L = decltype(loss);
    if constexpr (L::parameter == nullptr) return -1.0;
    else return loss.parameter_value();
  };
  CHECK(with_loss("huber", "--loss", std::nullopt, "--", "-", param) == 1.345);
  CHECK(with_loss("huber", "--loss", 2.5, "--", "-", param) == 2.5);
  CHECK(with_loss("cauchy", "--loss", std::nullopt, "--", "-", param) == 2.0);
  CHECK(with_loss("cauchy", "--loss", 0.5, "--", "-", param) == 0.5);
  CHECK(with_loss("quadratic", "--loss", std::nullopt, "--", "-", param) == -1.0);
  CHECK_THROWS_WITH(with_loss("quadratic", "loss", 1.0, "", "_", param), "loss: the quadratic loss takes no parameter");
  CHECK_THROWS_WITH(with_loss("huber", "loss", -1.0, "", "_", param), "huber_delta: huber delta must be positive and finite (got -1)");
  CHECK_THROWS_WITH(with_loss("cauchy", "--loss", std::numeric_limits<double>::infinity(), "--", "-", param),
                    "--cauchy-scale: cauchy scale must be positive and finite (got inf)");
  CHECK_THROWS_WITH(with_loss("l2", "--loss", std::nullopt, "--", "-", param), "--loss: 'l2' is not one of huber|quadratic|cauchy");

  std::map<std::string, double> given{{"--huber-delta", 3.0}};
  const auto from = [&](const std::string& key) -> std::optional<double> {
    const auto it = given.find(key);
    return it == given.end() ? std::nullopt : std::optional<double>(it->second);
  };
  CHECK(loss_parameter("huber", "--", "-", from) == std::optional<double>(3.0));
  CHECK_THROWS_WITH(loss_parameter("quadratic", "--", "-", from), "--huber-delta: only with loss huber (the loss is quadratic)");
  CHECK_THROWS_WITH(loss_parameter("cauchy", "--", "-", from), "--huber-delta: only with loss huber (the loss is cauchy)");
  given.clear();
  CHECK_FALSE(loss_parameter("cauchy", "--", "-", from));
}

TEST_CASE("pose calibration: the fields hold calibrate_pose_scales' numbers, region_options reads them back", "[front_end]") {
  const PoseScaleCalibration cal = some_calibration();
  const std::vector<CalibrationField> fields = pose_calibration_fields(cal);
  std::vector<std::string> keys;
  for (const CalibrationField& f : fields) {
    keys.emplace_back(f.key);
    CHECK(f.values.size() == (f.kind == FieldKind::Pair ? 2u : 1u));
    CHECK(std::string(f.doc).size() > 10);
  }
  CHECK(keys == std::vector<std::string>{"epsilon", "n", "rotation_scale", "translation_scale", "finite", "joint_scale",
                                         "joint_block_weights", "joint_finite", "joint_product_scales",
                                         "joint_product_finite", "failed_instances"});
  const double inf = std::numeric_limits<double>::infinity();
  const auto value = [&](const char* key) { return lookup_of(fields)(key).value(); };
  CHECK(value("epsilon") == std::vector<double>{0.2});
  CHECK(value("n") == std::vector<double>{40});
  CHECK(value("rotation_scale") == std::vector<double>{3.5});
  CHECK(value("translation_scale") == std::vector<double>{inf});  // its quantile is not finite
  CHECK(value("joint_block_weights") == std::vector<double>{0.75, 1.5});
  CHECK(value("joint_product_scales") == std::vector<double>{4.0, 5.0});
  CHECK(value("failed_instances") == std::vector<double>{2});
  // every key a rule reads is a field
  for (const auto& e : enum_names(RegionRule{}))
    for (const char* k : calibration_keys(e.value)) CHECK(std::find(keys.begin(), keys.end(), k) != keys.end());

  const PoseRegionOptions pc = region_options(RegionRule::PoseConformal, lookup_of(fields));
  CHECK(pc.rule == RegionRule::PoseConformal);
  CHECK(pc.scales.rotation == 3.5);
  CHECK(pc.scales.translation == inf);
  const PoseRegionOptions j = region_options(RegionRule::Joint, lookup_of(fields));
  CHECK(j.joint_scale.scale == 11.0);
  CHECK(j.joint_scale.rotation_weight == 0.75);
  CHECK(j.joint_scale.translation_weight == 1.5);
  const PoseRegionOptions jp = region_options(RegionRule::JointProduct, lookup_of(fields));
  CHECK(jp.joint_product_scales.rotation == 4.0);
  CHECK(jp.joint_product_scales.translation == 5.0);
  // the uncalibrated rules read nothing (an empty lookup is never called)
  CHECK(region_options(RegionRule::Unit, {}).rule == RegionRule::Unit);
  CHECK(region_options(RegionRule::Linearized, {}).rule == RegionRule::Linearized);
}

TEST_CASE("pose calibration: a missing key, a wrong size or a bad value is an error naming the key", "[front_end]") {
  const std::vector<CalibrationField> fields = pose_calibration_fields(some_calibration());
  for (const auto& e : enum_names(RegionRule{}))
    for (const char* key : calibration_keys(e.value)) {
      INFO(e.name << " without " << key);
      CHECK_THROWS_WITH(region_options(e.value, lookup_of(fields, key)),
                        std::string(key) + ": missing (calibrate-pose writes it) for region rule " + e.name);
    }
  const auto with = [&](const char* key, std::vector<double> v) {
    std::vector<CalibrationField> f = fields;
    for (CalibrationField& x : f)
      if (std::string(x.key) == key) x.values = std::move(v);
    return lookup_of(f);
  };
  CHECK_THROWS_WITH(region_options(RegionRule::Joint, with("joint_block_weights", {1.0})),
                    "joint_block_weights: expected two numbers");
  CHECK_THROWS_WITH(region_options(RegionRule::PoseConformal, with("rotation_scale", {1.0, 2.0})),
                    "rotation_scale: expected a number");
  CHECK_THROWS_WITH(region_options(RegionRule::Joint, with("joint_block_weights", {1.0, std::numeric_limits<double>::infinity()})),
                    "joint_block_weights: must be positive and finite, got inf");
  CHECK_THROWS_WITH(region_options(RegionRule::JointProduct, with("joint_product_scales", {1.0, -2.0})),
                    "joint_product_scales: must be positive (+inf allowed), got -2");
  CHECK_THROWS_WITH(region_options(RegionRule::PoseConformal, with("translation_scale", {0.0})),
                    "translation_scale: must be positive (+inf allowed), got 0");
  CHECK_THROWS_WITH(region_options(RegionRule::Joint, with("joint_scale", {std::numeric_limits<double>::quiet_NaN()})),
                    "joint_scale: must be positive (+inf allowed), got nan");
  // +inf is a valid scale (an unbounded region), as calibrate_pose_scales writes it
  CHECK(region_options(RegionRule::Joint, with("joint_scale", {std::numeric_limits<double>::infinity()})).joint_scale.scale ==
        std::numeric_limits<double>::infinity());

  CHECK_NOTHROW(check_calibration_chart("", "tangent"));
  CHECK_NOTHROW(check_calibration_chart("tangent", "tangent"));
  CHECK_THROWS_WITH(check_calibration_chart("euler-zyx", "tangent"),
                    "rotation: calibrated for 'euler-zyx', not 'tangent' (calibrate-pose again with that chart)");
}
