/// @file
/// Names of the library's user-facing choices, for every front end (the CLI, Python, your own).
///
/// Each enum keeps its one table of names beside its definition, found by argument-dependent lookup
/// as `enum_names(E{})` (an array of {value, name}); this header turns such a table into
/// `to_string`, `from_string` and the "a|b|c" list an error or a usage text shows. Type families
/// (scores, rotation charts, losses) carry `static constexpr const char* name` and are listed as
/// tuples; pipeline/front_end.hpp dispatches on them.
///
/// Read next: `pipeline/front_end.hpp` (the built-in choices by name, and the pose calibration's
/// keys).
#pragma once

#include <array>
#include <cstddef>
#include <string>
#include <string_view>
#include <tuple>
#include <utility>
#include <vector>

#include "conformal_pose/core/common.hpp"

namespace conformal_pose {

/// One entry of an enum's name table.
template <class E>
struct EnumName {
  E value;           ///< the enumerator
  const char* name;  ///< its front-end name, unique within the table ("pose-conformal" for PoseConformal)
};

/// The name of `v` in `table` ("unknown" for a value the table lacks: a cast from an integer).
/// @tparam E the enum.
/// @tparam K the table's length.
/// @param table an enum's name table, as `enum_names(E{})` returns it.
/// @param v the value to name.
/// @return the name of the first entry whose value is `v`, or "unknown".
template <class E, std::size_t K>
constexpr const char* name_in(const std::array<EnumName<E>, K>& table, E v) {
  for (const EnumName<E>& e : table)
    if (e.value == v) return e.name;
  return "unknown";
}

/// Whether `v` is one of enum E's enumerators, by its name table: false for an integer cast to E.
/// @tparam E an enum with an `enum_names(E)` table found by argument-dependent lookup.
/// @param v the value to check.
/// @return true when some table entry has value `v`.
template <class E>
constexpr bool is_enumerator(E v) {
  for (const auto& e : enum_names(E{}))
    if (e.value == v) return true;
  return false;
}

/// The names of enum E, in table order.
/// @tparam E an enum with an `enum_names(E)` table found by argument-dependent lookup.
/// @return one string per table entry.
template <class E>
std::vector<std::string> enum_name_list() {
  std::vector<std::string> out;
  for (const auto& e : enum_names(E{})) out.emplace_back(e.name);
  return out;
}

/// The `name`s of the types of tuple T (scores, charts, losses), in tuple order.
/// @tparam Tuple a std::tuple of default-constructible types, each with `static constexpr const
///   char* name` (e.g. BuiltinScores).
/// @return one string per tuple element.
template <class Tuple>
std::vector<std::string> type_name_list() {
  return std::apply([](auto... tags) { return std::vector<std::string>{std::string(decltype(tags)::name)...}; }, Tuple{});
}

/// `names` joined by `sep`: the "a|b|c" of an error or a usage text.
/// @param names the items, in the order wanted.
/// @param sep separator put between consecutive items (none before the first or after the last).
/// @return the joined string; empty for no names.
inline std::string join_names(const std::vector<std::string>& names, const char* sep = "|") {
  std::string out;
  for (const std::string& n : names) out += (out.empty() ? "" : sep) + n;
  return out;
}

/// The names of enum E joined by `sep`, in table order.
/// @tparam E an enum with an `enum_names(E)` table.
/// @param sep separator between names.
/// @return e.g. "unit|linearized|pose-conformal|joint|joint-product" for RegionRule.
template <class E>
std::string enum_choices(const char* sep = "|") {
  return join_names(enum_name_list<E>(), sep);
}

/// The value of enum E named `name`; invalid_argument "WHAT: 'NAME' is not one of a|b|c" otherwise.
/// @tparam E an enum with an `enum_names(E)` table.
/// @param name the front-end name, matched exactly (case-sensitive).
/// @param what the option or key the name came from, used only in the error message.
/// @return the enumerator whose table name equals `name`.
/// @throws invalid_argument when no entry matches; the message lists the valid names.
template <class E>
E from_string(std::string_view name, std::string_view what) {
  for (const auto& e : enum_names(E{}))
    if (name == e.name) return e.value;
  throw invalid_argument(std::string(what) + ": '" + std::string(name) + "' is not one of " + enum_choices<E>());
}

/// The `name`s of the types of tuple T joined by `sep`.
/// @tparam Tuple a std::tuple of types with `static constexpr const char* name`.
/// @param sep separator between names.
/// @return e.g. "huber|quadratic|cauchy" for BuiltinLosses.
template <class Tuple>
std::string type_choices(const char* sep = "|") {
  return join_names(type_name_list<Tuple>(), sep);
}

namespace detail {
template <class Tuple, std::size_t I, class R, class F>
R with_named_type_from(std::string_view name, std::string_view what, F& f) {
  if constexpr (I == std::tuple_size_v<Tuple>) {
    throw invalid_argument(std::string(what) + ": '" + std::string(name) + "' is not one of " + type_choices<Tuple>());
  } else {
    using T = std::tuple_element_t<I, Tuple>;
    if (name == T::name) return f(T{});
    return with_named_type_from<Tuple, I + 1, R>(name, what, f);
  }
}
}  // namespace detail

/// Calls f(T{}) for the type T of tuple `Tuple` whose `name` is `name` and returns its result;
/// invalid_argument "WHAT: 'NAME' is not one of a|b|c" otherwise. f is instantiated for every type
/// of the tuple, and each must give the result type of the first.
/// @tparam Tuple a non-empty std::tuple of default-constructible types with `static constexpr
///   const char* name`.
/// @param name the type's name, matched exactly.
/// @param what the option or key the name came from, used only in the error message.
/// @param f callable taking any element type of Tuple by value (a tag object).
/// @return f(T{}) for the matching type T.
/// @throws invalid_argument when no type is named `name`; whatever f throws propagates.
template <class Tuple, class F>
auto with_named_type(std::string_view name, std::string_view what, F&& f) -> decltype(f(std::tuple_element_t<0, Tuple>{})) {
  return detail::with_named_type_from<Tuple, 0, decltype(f(std::tuple_element_t<0, Tuple>{}))>(name, what, f);
}

}  // namespace conformal_pose
