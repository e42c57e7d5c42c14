// `evaluate --detector FILE.json`: a replica's simulated detector with some of its DetectorModel
// fields replaced, for tools/fit-replica.py and for users who want to see the methods under their own
// detector's error statistics. Keys are the field names; a key not listed here is an error.
#pragma once

#include <map>
#include <string>

#include "cli_common.hpp"
#include "conformal_pose/evaluation/replica.hpp"

namespace cp_cli {

namespace impl {

/// "a, b, c": the keys of a name table, for an error message.
template <class Map>
std::string keys_of(const Map& m) {
  std::string out;
  for (const auto& kv : m) out += (out.empty() ? "" : ", ") + kv.first;
  return out;
}

inline void image_errors_fields(const json& j, const std::string& path, conformal_pose::evaluation::ImageErrors& e) {
  if (!j.is_object()) throw CliError(path + ": expected an object");
  const std::map<std::string, double*> fields{{"offset_px", &e.offset_px},
                                              {"scale_log_spread", &e.scale_log_spread},
                                              {"rotation_deg", &e.rotation_deg},
                                              {"symmetric_label_share", &e.symmetric_label_share}};
  for (auto it = j.begin(); it != j.end(); ++it) {
    const auto f = fields.find(it.key());
    if (f == fields.end())
      throw CliError(join(path, it.key().c_str()) + ": unknown key (" + keys_of(fields) + ")");
    *f->second = number(*it, join(path, it.key().c_str()));
  }
}

}  // namespace impl

/// `base` with the fields of the JSON object `j` (read from `file`) replaced; validated. A file that
/// sets sigma_median_px and not keypoint_sigma_median_px means one median for every keypoint, so it
/// clears the per-keypoint medians (SPEED's), which would otherwise override it.
inline conformal_pose::evaluation::DetectorModel detector_model(const json& j, const std::string& file,
                                                                conformal_pose::evaluation::DetectorModel base) {
  if (!j.is_object()) throw CliError(file + ": expected a JSON object of DetectorModel fields");
  using D = conformal_pose::evaluation::DetectorModel;
  const std::map<std::string, double D::*> numbers{{"sigma_median_px", &D::sigma_median_px},
                                                   {"sigma_log_spread", &D::sigma_log_spread},
                                                   {"max_aspect", &D::max_aspect},
                                                   {"miscalibration_log_spread", &D::miscalibration_log_spread},
                                                   {"occlusion_probability", &D::occlusion_probability},
                                                   {"occlusion_error_min_px", &D::occlusion_error_min_px},
                                                   {"occlusion_error_max_px", &D::occlusion_error_max_px},
                                                   {"occlusion_sigma_inflation", &D::occlusion_sigma_inflation}};
  const std::map<std::string, int D::*> integers{{"occluded_min", &D::occluded_min}, {"occluded_max", &D::occluded_max}};
  enum Structured { kKeypointSigmas, kImageErrors, kImageErrorsPerObject };
  const std::map<std::string, Structured> structured{{"keypoint_sigma_median_px", kKeypointSigmas},
                                                     {"image_errors", kImageErrors},
                                                     {"image_errors_per_object", kImageErrorsPerObject}};
  for (auto it = j.begin(); it != j.end(); ++it) {
    const std::string& key = it.key();
    const std::string path = file + ": " + key;
    if (const auto f = numbers.find(key); f != numbers.end()) {
      base.*(f->second) = number(*it, path);
    } else if (const auto g = integers.find(key); g != integers.end()) {
      if (!it->is_number_integer() || it->get<long long>() < -1000000 || it->get<long long>() > 1000000)
        throw CliError(path + ": expected an integer in [-1e6, 1e6]");
      base.*(g->second) = it->get<int>();
    } else if (const auto h = structured.find(key); h == structured.end()) {
      throw CliError(path + ": unknown key (a DetectorModel field: " + impl::keys_of(numbers) + ", " +
                     impl::keys_of(integers) + ", " + impl::keys_of(structured) + ")");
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
        std::size_t used = 0;
        int id = -1;
        try {
          id = std::stoi(o.key(), &used);
        } catch (const std::exception&) {
          used = 0;
        }
        if (used == 0 || used != o.key().size() || id < 0) throw CliError(where + ": the key must be an object id");
        // An object's entry starts from its current whole-image errors, so a file may set one field.
        conformal_pose::evaluation::ImageErrors e = base.image_errors_for(id);
        impl::image_errors_fields(*o, where, e);
        base.image_errors_per_object[id] = e;
      }
    }
  }
  if (j.contains("sigma_median_px") && !j.contains("keypoint_sigma_median_px")) base.keypoint_sigma_median_px.clear();
  at_field(file, [&] { base.validate(); });
  return base;
}

}  // namespace cp_cli
