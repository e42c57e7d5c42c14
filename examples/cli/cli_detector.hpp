// `evaluate --detector FILE.json`: a replica's simulated detector with some of its DetectorModel
// fields replaced, for tools/fit-replica.py and for users who want to see the methods under their own
// detector's error statistics. Keys are the field names; a key not listed here is an error.
#pragma once

#include <map>
#include <optional>
#include <string>

#include "../evaluation/bop_reader.hpp"
#include "cli_common.hpp"
#include "conformal_pose/evaluation/replica.hpp"

namespace cp_cli {

namespace impl {

/// "a, b, c": the names of a model's fields, for an error message.
template <class Fields>
std::string names_of(const Fields& fields) {
  std::string out;
  for (const auto& f : fields) out += (out.empty() ? "" : ", ") + std::string(f.name);
  return out;
}

/// Sets the field of `model` that `key` names from `j`; false when no scalar field has that name.
template <class Model>
bool set_field(Model& model, const std::string& key, const json& j, const std::string& path) {
  for (const conformal_pose::evaluation::NamedField<Model>& f : Model::fields()) {
    if (key != f.name) continue;
    if (f.real) {
      model.*f.real = number(j, path);
    } else {
      if (!j.is_number_integer() || j.get<long long>() < -1000000 || j.get<long long>() > 1000000)
        throw CliError(path + ": expected an integer in [-1e6, 1e6]");
      model.*f.integer = j.get<int>();
    }
    return true;
  }
  return false;
}

inline void image_errors_fields(const json& j, const std::string& path, conformal_pose::evaluation::ImageErrors& e) {
  if (!j.is_object()) throw CliError(path + ": expected an object");
  for (auto it = j.begin(); it != j.end(); ++it) {
    const std::string where = join(path, it.key().c_str());
    if (!set_field(e, it.key(), *it, where))
      throw CliError(where + ": unknown key (" + names_of(conformal_pose::evaluation::ImageErrors::fields()) + ")");
  }
}

}  // namespace impl

/// `base` with the fields of the JSON object `j` (read from `file`) replaced; validated. A file that
/// sets sigma_median_px and not keypoint_sigma_median_px means one median for every keypoint, so it
/// clears the per-keypoint medians (SPEED's), which would otherwise override it.
inline conformal_pose::evaluation::DetectorModel detector_model(const json& j, const std::string& file,
                                                                conformal_pose::evaluation::DetectorModel base) {
  if (!j.is_object()) throw CliError(file + ": expected a JSON object of DetectorModel fields");
  enum Structured { kKeypointSigmas, kImageErrors, kImageErrorsPerObject };
  const std::map<std::string, Structured> structured{{"keypoint_sigma_median_px", kKeypointSigmas},
                                                     {"image_errors", kImageErrors},
                                                     {"image_errors_per_object", kImageErrorsPerObject}};
  for (auto it = j.begin(); it != j.end(); ++it) {
    const std::string& key = it.key();
    const std::string path = file + ": " + key;
    const auto h = structured.find(key);
    if (h == structured.end()) {
      if (!impl::set_field(base, key, *it, path)) {
        std::string names = impl::names_of(conformal_pose::evaluation::DetectorModel::fields());
        for (const auto& kv : structured) names += ", " + kv.first;
        throw CliError(path + ": unknown key (a DetectorModel field: " + names + ")");
      }
    } else if (h->second == kKeypointSigmas) {
      base.keypoint_sigma_median_px.clear();
      array(*it, path);
      for (std::size_t n = 0; n < it->size(); ++n) base.keypoint_sigma_median_px.push_back(number((*it)[n], index(path, n)));
    } else if (h->second == kImageErrors) {
      impl::image_errors_fields(*it, path, base.image_errors);
    } else {
      if (!it->is_object()) throw CliError(path + ": expected an object keyed by object id");
      for (auto o = it->begin(); o != it->end(); ++o) {
        const std::string where = path + "." + o.key();
        const std::optional<int> id = cp_eval::bop::id_from_key(o.key());
        if (!id) throw CliError(where + ": the key must be an object id (decimal digits)");
        // An object's entry starts from its current whole-image errors, so a file may set one field.
        conformal_pose::evaluation::ImageErrors e = base.image_errors_for(*id);
        impl::image_errors_fields(*o, where, e);
        base.image_errors_per_object[*id] = e;
      }
    }
  }
  if (j.contains("sigma_median_px") && !j.contains("keypoint_sigma_median_px")) base.keypoint_sigma_median_px.clear();
  at_field(file, [&] { base.validate(); });
  return base;
}

}  // namespace cp_cli
