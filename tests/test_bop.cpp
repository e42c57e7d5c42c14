// The BOP reader and writer (examples/evaluation/bop_*.hpp): a replica written in BOP's format reads
// back to the same instances and evaluates to the same numbers, bit for bit; the matching of
// predictions to ground truth; the results CSV; every bad input named by file, line or key.
#include <algorithm>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include <catch2/catch.hpp>

#include "temp_dir.hpp"
#include "test_util.hpp"

#if !defined(CONFORMAL_POSE_HAVE_BASELINES) && defined(__has_include)
#if __has_include(<libqhull_r/qhull_ra.h>)
#define CONFORMAL_POSE_HAVE_BASELINES 1
#endif
#endif

#include "../examples/evaluation/bop_reader.hpp"
#include "../examples/evaluation/bop_writer.hpp"
#include "../examples/evaluation/methods.hpp"
#include "../examples/evaluation/report.hpp"

namespace {

namespace cp = conformal_pose;
namespace ev = conformal_pose::evaluation;
namespace fs = std::filesystem;
namespace bop = cp_eval::bop;
using cp_eval::Method;

using cp_test::TempDir;

void write_files(const fs::path& dir, const bop::FileList& files) {
  for (const auto& [rel, text] : files) {
    fs::create_directories((dir / rel).parent_path());
    std::ofstream(dir / rel, std::ios::binary) << text;
  }
}

std::string slurp(const fs::path& p) {
  std::ifstream f(p, std::ios::binary);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

/// Duck (9, no symmetry) and eggbox (10, a half turn) of an LM-O replica.
std::vector<ev::EvaluationSplit> duck_and_eggbox(std::uint64_t seed, int cal, int test) {
  std::vector<ev::EvaluationSplit> all = ev::make_lmo_replica(seed, cal, test), out;
  for (auto& s : all)
    if (s.object_id == 9 || s.object_id == 10) out.push_back(std::move(s));
  return out;
}

bop::ReadOptions options_for(const fs::path& dir) {
  bop::ReadOptions o;
  o.dataset = dir;
  o.keypoints = dir / "keypoints.json";
  o.predictions = dir / "predictions.jsonl";
  o.calibration_scenes = {1};
  return o;
}

/// results.json's figures, per object in split order (the replica keys objects by name, BOP by
/// obj_id), without the timings, which no two runs share.
std::string untimed(cp_eval::ojson j) {
  for (auto& [name, m] : j["methods"].items()) {
    m["mean"].erase("us_per_instance");
    cp_eval::ojson per = cp_eval::ojson::array();
    for (auto& [obj, s] : m["per_object"].items()) {
      s.erase("us_per_instance");
      per.push_back(s);
    }
    m["per_object"] = per;
  }
  return j["methods"].dump();
}

cp_eval::EvaluationOptions small_options() {
  cp_eval::EvaluationOptions o;
  o.ransag_trials = 200;
  o.monte_carlo_draws = 40;
  if (!cp_eval::have_baselines()) o.methods = {Method::PaperUnit, Method::OursLinearized, Method::OursPoseConformal,
                                               Method::OursJoint, Method::OursJointProduct};
  return o;
}

void require_same_instances(const ev::EvaluationSplit& a, const ev::EvaluationSplit& b) {
  REQUIRE(a.calibration.size() == b.calibration.size());
  REQUIRE(a.test.size() == b.test.size());
  REQUIRE(a.symmetry.size() == b.symmetry.size());
  for (std::size_t k = 0; k < a.symmetry.size(); ++k) {
    CHECK(a.symmetry.transforms()[k].R == b.symmetry.transforms()[k].R);
    CHECK(a.symmetry.transforms()[k].t == b.symmetry.transforms()[k].t);
  }
  CHECK(a.camera.K() == b.camera.K());
  CHECK(a.image_size == b.image_size);
  for (int part = 0; part < 2; ++part) {
    const auto& x = part ? a.test : a.calibration;
    const auto& y = part ? b.test : b.calibration;
    for (std::size_t i = 0; i < x.size(); ++i) {
      INFO("part " << part << " instance " << i);
      CHECK(x[i].index == y[i].index);
      CHECK(x[i].pose_gt.R == y[i].pose_gt.R);
      CHECK(x[i].pose_gt.t == y[i].pose_gt.t);
      CHECK(x[i].keypoints_3d == y[i].keypoints_3d);
      CHECK(x[i].keypoints_2d_gt == y[i].keypoints_2d_gt);
      REQUIRE(x[i].predictions.size() == y[i].predictions.size());
      for (std::size_t n = 0; n < x[i].predictions.size(); ++n) {
        CHECK(x[i].predictions[n].mean() == y[i].predictions[n].mean());
        CHECK(x[i].predictions[n].cov() == y[i].predictions[n].cov());
      }
      CHECK(x[i].scene_id == y[i].scene_id);
      CHECK(x[i].im_id == y[i].im_id);
      CHECK(x[i].gt_index == y[i].gt_index);
      CHECK(x[i].visib_fract == y[i].visib_fract);
      CHECK(!y[i].camera);  // one camera for the whole split
    }
  }
}

}  // namespace

TEST_CASE("a replica written as BOP reads back to the same instances and evaluates to the same numbers",
          "[bop]") {
  const auto splits = duck_and_eggbox(cp_test::seed_from_test_name(), 60, 70);
  const bop::BopExport ex = bop::export_bop(splits);
  TempDir tmp;
  write_files(tmp.path, ex.files);
  const bop::Dataset d = bop::read_dataset(options_for(tmp.path));
  REQUIRE(d.splits.size() == 2);
  CHECK(d.scenes == 2);
  CHECK(d.images == 130);
  CHECK(d.gt_instances == 260);
  CHECK(d.predictions == 260);
  CHECK(d.predictions_without_gt() == 0);
  CHECK(d.gt_without_prediction() == 0);
  CHECK(d.gt_of_unpredicted_objects == 0);
  CHECK(d.splits[0].name == "9");
  CHECK(d.splits[1].name == "10");
  CHECK(d.splits[1].symmetry.size() == 2);
  CHECK_FALSE(d.splits[0].simulated);
  for (std::size_t s = 0; s < 2; ++s) require_same_instances(ex.splits[s], d.splits[s]);

  // The lengths the writer could not keep exactly are few: the export changes at most a few
  // translations in the last bit, and nothing else.
  std::size_t changed = 0;
  for (std::size_t s = 0; s < 2; ++s)
    for (std::size_t i = 0; i < splits[s].test.size(); ++i) {
      CHECK(ex.splits[s].test[i].pose_gt.R == splits[s].test[i].pose_gt.R);
      CHECK((ex.splits[s].test[i].pose_gt.t - splits[s].test[i].pose_gt.t).norm() <= 1e-15);
      changed += ex.splits[s].test[i].pose_gt.t != splits[s].test[i].pose_gt.t;
    }
  CHECK(changed <= splits[0].test.size() / 4);

  for (cp_eval::SymmetryHandling symmetry : cp_eval::kSymmetryHandlings) {
    cp_eval::EvaluationOptions o = small_options();
    o.symmetry = symmetry;
    const auto a = cp_eval::evaluate("lmo", ex.splits, o);
    const auto b = cp_eval::evaluate("lmo", d.splits, o);
    CHECK(untimed(cp_eval::results_json(a)) == untimed(cp_eval::results_json(b)));
  }
}

TEST_CASE("the BOP results CSV parses back to the estimator's poses", "[bop]") {
  const auto splits = duck_and_eggbox(cp_test::seed_from_test_name(), 20, 30);
  const bop::BopExport ex = bop::export_bop(splits);
  const cp_eval::EvaluationOptions o;
  const bop::ResultsCsv csv = bop::results_csv(ex.splits, o);
  CHECK(csv.failed == 0);
  CHECK(csv.rows == 60);
  std::istringstream in(csv.text);
  std::string line;
  std::getline(in, line);
  CHECK(line == "scene_id,im_id,obj_id,score,R,t,time");
  std::size_t rows = 0;
  std::map<std::pair<int, int>, std::string> time_of_image;
  while (std::getline(in, line)) {
    ++rows;
    std::vector<std::string> f;
    std::stringstream ss(line);
    for (std::string x; std::getline(ss, x, ',');) f.push_back(x);
    REQUIRE(f.size() == 7);
    const int scene = std::stoi(f[0]), im = std::stoi(f[1]), obj = std::stoi(f[2]);
    CHECK(scene == 2);
    CHECK(f[3] == "1");
    std::istringstream rs(f[4]), ts(f[5]);
    cp::Pose<double> p;
    for (int i = 0; i < 9; ++i) rs >> p.R(i / 3, i % 3);
    for (int i = 0; i < 3; ++i) ts >> p.t(i);
    p.t /= 1000.0;
    // BOP's rule: one time for every estimate of an image.
    const auto [it, fresh] = time_of_image.emplace(std::make_pair(scene, im), f[6]);
    if (!fresh) CHECK(it->second == f[6]);
    CHECK(std::stod(f[6]) > 0.0);
    const auto& sp = ex.splits[obj == 9 ? 0 : 1];
    REQUIRE(sp.object_id == obj);
    const auto& inst = sp.test.at(std::size_t(im));
    auto est = cp_eval::impl::make_estimator(sp.camera, inst.keypoints_3d, o);
    const cp::PoseSolution& s = est.estimate(inst.predictions);
    REQUIRE(s.ok());
    CHECK((p.R - s.pose().R).norm() <= 1e-9 * s.pose().R.norm());
    CHECK((p.t - s.pose().t).norm() <= 1e-9 * s.pose().t.norm());
  }
  CHECK(rows == 60);
}

TEST_CASE("BOP matching: gt_index, nearest centre for an object shown twice, unmatched counted", "[bop]") {
  // Two ducks in image 0 of scene 1, predictions for both without gt_index, in swapped order; one
  // prediction for an image without a duck; one ground-truth ape without any prediction of its object.
  const auto splits = duck_and_eggbox(cp_test::seed_from_test_name(), 4, 4);
  const ev::EvaluationSplit& duck = splits[0];
  TempDir tmp;
  const auto K = duck.camera.K();
  std::ostringstream cam, gt, kp, pred;
  const auto row_major = [](const Eigen::Matrix3d& M) {
    std::ostringstream o;
    o.precision(17);
    for (int i = 0; i < 9; ++i) o << (i ? ", " : "") << M(i / 3, i % 3);
    return o.str();
  };
  const auto vec3 = [](const Eigen::Vector3d& v) {
    std::ostringstream o;
    o.precision(17);
    o << v(0) << ", " << v(1) << ", " << v(2);
    return o.str();
  };
  const auto& a = duck.calibration[0];
  const auto& b = duck.calibration[1];
  const auto& c = duck.calibration[2];
  cam << "{\"0\": {\"cam_K\": [" << row_major(K) << "]}, \"1\": {\"cam_K\": [" << row_major(K) << "]}}";
  gt << "{\"0\": [{\"cam_R_m2c\": [" << row_major(a.pose_gt.R) << "], \"cam_t_m2c\": [" << vec3(a.pose_gt.t * 1000.0)
     << "], \"obj_id\": 9}, {\"cam_R_m2c\": [" << row_major(b.pose_gt.R) << "], \"cam_t_m2c\": ["
     << vec3(b.pose_gt.t * 1000.0) << "], \"obj_id\": 9}, {\"cam_R_m2c\": [1, 0, 0, 0, 1, 0, 0, 0, 1], "
     << "\"cam_t_m2c\": [0, 0, 1000], \"obj_id\": 1}], \"1\": []}";
  kp << "{\"9\": [";
  for (std::size_t n = 0; n < duck.test[0].keypoints_3d.size(); ++n)
    kp << (n ? ", " : "") << "[" << vec3(duck.test[0].keypoints_3d[n] * 1000.0) << "]";
  kp << "]}";
  const auto line = [&](const ev::EvaluationInstance& im, int image) {
    std::ostringstream o;
    o.precision(17);
    o << "{\"scene_id\": 1, \"im_id\": " << image << ", \"obj_id\": 9, \"keypoints_px\": [";
    for (std::size_t n = 0; n < im.predictions.size(); ++n)
      o << (n ? ", " : "") << "[" << im.predictions[n].mean()(0) << ", " << im.predictions[n].mean()(1) << "]";
    o << "], \"covariances_px2\": [";
    for (std::size_t n = 0; n < im.predictions.size(); ++n) {
      const auto& S = im.predictions[n].cov();
      o << (n ? ", " : "") << "[[" << S(0, 0) << ", " << S(0, 1) << "], [" << S(1, 0) << ", " << S(1, 1) << "]]";
    }
    o << "]}\n";
    return o.str();
  };
  pred << line(b, 0) << line(a, 0) << line(c, 1);
  write_files(tmp.path, {{"camera.json", "{\"width\": 640, \"height\": 480}"},
                         {"models/models_info.json", "{\"1\": {}, \"9\": {}}"},
                         {"test/000001/scene_camera.json", cam.str()},
                         {"test/000001/scene_gt.json", gt.str()},
                         {"keypoints.json", kp.str()},
                         {"predictions.jsonl", pred.str()}});
  bop::ReadOptions o = options_for(tmp.path);
  o.calibration_scenes.clear();
  o.calibration_fraction = 0.5;
  const bop::Dataset d = bop::read_dataset(o);
  REQUIRE(d.splits.size() == 1);
  CHECK(d.gt_instances == 3);
  CHECK(d.predictions == 3);
  CHECK(d.gt_of_unpredicted_objects == 1);  // the ape
  REQUIRE(d.objects.size() == 1);
  CHECK(d.objects[0].predictions_without_gt == 1);  // image 1 has no duck
  CHECK(d.objects[0].gt_without_prediction == 0);
  CHECK(d.objects[0].calibration + d.objects[0].test == 2);
  CHECK(d.objects[0].calibration == 1);
  // Each prediction went to its own duck, whatever the line order.
  std::vector<const ev::EvaluationInstance*> all;
  for (const auto& im : d.splits[0].calibration) all.push_back(&im);
  for (const auto& im : d.splits[0].test) all.push_back(&im);
  for (const ev::EvaluationInstance* im : all) {
    const auto& src = im->gt_index == 0 ? a : b;
    CHECK(im->predictions[0].mean() == src.predictions[0].mean());
    CHECK((im->pose_gt.t - src.pose_gt.t).norm() < 1e-12);
  }
}

namespace {

/// A valid small dataset in `dir`, from a replica; returns the read options.
bop::ReadOptions valid_dataset(const fs::path& dir) {
  write_files(dir, bop::export_bop(duck_and_eggbox(5, 12, 12)).files);
  return options_for(dir);
}

void replace_in(const fs::path& file, const std::string& from, const std::string& to) {
  std::string s = slurp(file);
  const auto at = s.find(from);
  REQUIRE(at != std::string::npos);
  s.replace(at, from.size(), to);
  std::ofstream(file, std::ios::binary) << s;
}

void require_error(const bop::ReadOptions& o, const std::string& a, const std::string& b = "") {
  try {
    (void)bop::read_dataset(o);
    FAIL("no error; expected one naming '" << a << "' and '" << b << "'");
  } catch (const cp::invalid_argument& e) {
    const std::string m = e.what();
    INFO(m);
    CHECK(m.find(a) != std::string::npos);
    CHECK(m.find(b) != std::string::npos);
  }
}

}  // namespace

TEST_CASE("BOP bad input: each error names the file and the line or key", "[bop][errors]") {
  SECTION("a missing scene file") {
    TempDir t;
    const auto o = valid_dataset(t.path);
    fs::remove(t.path / "test/000002/scene_gt.json");
    require_error(o, "000002/scene_gt.json", "missing");
  }
  SECTION("one edit of a valid file: a cam_K, a keypoint count, a covariance, an obj_id") {
    struct Edit {
      const char* file;
      const char* from;
      const char* to;
      const char* where;
      const char* what;
    };
    const Edit edits[] = {
        {"test/000001/scene_camera.json", "1.0\n", "0.5\n", "000001/scene_camera.json: \"0\".cam_K", "not a camera"},
        {"predictions.jsonl", "\"keypoints_px\":[[", "\"keypoints_px\":[[1,2],[", "predictions.jsonl:1.keypoints_px",
         "10 keypoints, but object 9 has 9"},
        {"predictions.jsonl", "\"covariances_px2\":[[[", "\"covariances_px2\":[[[-",
         "predictions.jsonl:1.covariances_px2[0]", "covariance"},
        {"predictions.jsonl", "\"obj_id\":9", "\"obj_id\":7", "predictions.jsonl:1.obj_id", "object 7 has no keypoints in"},
    };
    for (const Edit& e : edits) {
      INFO(e.file << ": " << e.from << " -> " << e.to);
      TempDir t;
      const auto o = valid_dataset(t.path);
      replace_in(t.path / e.file, e.from, e.to);
      require_error(o, e.where, e.what);
    }
  }
  SECTION("a cam_R_m2c that is not a rotation") {
    TempDir t;
    const auto o = valid_dataset(t.path);
    const std::string gt = slurp(t.path / "test/000002/scene_gt.json");
    const auto at = gt.find("\"cam_R_m2c\": [\n") + 15;
    const auto end = gt.find(',', at);
    replace_in(t.path / "test/000002/scene_gt.json", gt.substr(at, end - at), "        3.5");
    require_error(o, "000002/scene_gt.json: \"0\"[0].cam_R_m2c", "not a rotation");
  }
  SECTION("a symmetry whose last row is not 0 0 0 1, or whose 3x3 part is not a rotation") {
    TempDir t;
    const auto o = valid_dataset(t.path);
    const fs::path info = t.path / "models/models_info.json";
    const std::string good = slurp(info);
    replace_in(info, "1.0\n      ]", "2.0\n      ]");
    require_error(o, "models_info.json: \"10\".symmetries_discrete[0]", "last row");
    std::ofstream(info, std::ios::binary) << good;
    replace_in(info, "-1.0", "-2.0");
    require_error(o, "models_info.json: \"10\".symmetries_discrete[0]", "not a rotation");
  }
  SECTION("a duplicate prediction key") {
    TempDir t;
    const auto o = valid_dataset(t.path);
    const std::string lines = slurp(t.path / "predictions.jsonl");
    const std::string first = lines.substr(0, lines.find('\n') + 1);
    std::ofstream(t.path / "predictions.jsonl", std::ios::binary | std::ios::app) << first;
    require_error(o, "predictions.jsonl:49", "duplicate prediction: scene 1 image 0 obj 9");
    // with gt_index (the odd images' lines carry it)
    const std::size_t second_line = lines.find('\n', lines.find('\n') + 1) + 1;
    const std::string third = lines.substr(second_line, lines.find('\n', second_line) - second_line + 1);
    std::ofstream(t.path / "predictions.jsonl", std::ios::binary) << lines << third;
    require_error(o, "predictions.jsonl:49", "gt_index 0 already on line 3");
  }
  SECTION("a JSON Lines file with a truncated last line") {
    TempDir t;
    const auto o = valid_dataset(t.path);
    const std::string lines = slurp(t.path / "predictions.jsonl");
    std::ofstream(t.path / "predictions.jsonl", std::ios::binary) << lines.substr(0, lines.size() - 40);
    require_error(o, "predictions.jsonl:48", "the last line is truncated");
  }
  SECTION("a missing dataset, split, keypoints file or models_info") {
    TempDir t;
    auto o = valid_dataset(t.path);
    auto bad = o;
    bad.split = "val";
    require_error(bad, "val", "no such split folder");
    bad = o;
    bad.keypoints = t.path / "nope.json";
    require_error(bad, "nope.json", "missing");
    fs::remove_all(t.path / "models");
    require_error(o, t.path.string(), "models_info.json");
  }
}

TEST_CASE("BOP split: a seeded draw per object, the same for a seed, calibration scenes exact", "[bop]") {
  TempDir t;
  bop::ReadOptions o = valid_dataset(t.path);
  o.calibration_scenes.clear();
  o.calibration_fraction = 0.25;
  o.seed = 3;
  const bop::Dataset a = bop::read_dataset(o), b = bop::read_dataset(o);
  o.seed = 4;
  const bop::Dataset c = bop::read_dataset(o);
  REQUIRE(a.splits.size() == 2);
  for (std::size_t s = 0; s < 2; ++s) {
    CHECK(a.splits[s].calibration.size() == 6);  // round(0.25 * 24)
    CHECK(a.splits[s].test.size() == 18);
    for (std::size_t i = 0; i < 6; ++i) {
      CHECK(a.splits[s].calibration[i].scene_id == b.splits[s].calibration[i].scene_id);
      CHECK(a.splits[s].calibration[i].im_id == b.splits[s].calibration[i].im_id);
      CHECK(a.splits[s].calibration[i].index == i);
    }
  }
  bool differs = false;
  for (std::size_t i = 0; i < 6; ++i)
    differs = differs || a.splits[0].calibration[i].scene_id != c.splits[0].calibration[i].scene_id ||
              a.splits[0].calibration[i].im_id != c.splits[0].calibration[i].im_id;
  CHECK(differs);
  CHECK(a.split_rule.find("seed 3") != std::string::npos);
}
