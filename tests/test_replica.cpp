// Tests for evaluation/geometry_data.hpp and evaluation/replica.hpp: the embedded figures against
// the repository's data/, the SPEED conventions on real images, determinism and the detector model's statistics.
#include <cmath>
#include <complex>
#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Geometry>
#include <nlohmann/json.hpp>

#include "conformal_pose/evaluation/geometry_data.hpp"
#include "conformal_pose/evaluation/replica.hpp"
#include "conformal_pose/metrics/metrics.hpp"
#include "data_util.hpp"
#include "test_util.hpp"

using namespace conformal_pose;
using namespace conformal_pose::evaluation;

namespace {

nlohmann::json load_data(const std::string& file) { return nlohmann::json::parse(cp_test::read_data(file)); }

void check_images_equal(const EvaluationInstance& a, const EvaluationInstance& b) {
  REQUIRE(a.object_id == b.object_id);
  REQUIRE(a.object_name == b.object_name);
  REQUIRE(a.index == b.index);
  REQUIRE(a.pose_gt.R == b.pose_gt.R);
  REQUIRE(a.pose_gt.t == b.pose_gt.t);
  REQUIRE(a.keypoints_3d == b.keypoints_3d);
  REQUIRE(a.keypoints_2d_gt == b.keypoints_2d_gt);
  REQUIRE(a.predictions.size() == b.predictions.size());
  for (std::size_t n = 0; n < a.predictions.size(); ++n) {
    REQUIRE(a.predictions[n].mean() == b.predictions[n].mean());
    REQUIRE(a.predictions[n].cov() == b.predictions[n].cov());
  }
  REQUIRE(a.miscalibration == b.miscalibration);
  REQUIRE(a.occluded == b.occluded);
}

void check_splits_equal(const std::vector<EvaluationSplit>& a, const std::vector<EvaluationSplit>& b) {
  REQUIRE(a.size() == b.size());
  for (std::size_t s = 0; s < a.size(); ++s) {
    REQUIRE(a[s].name == b[s].name);
    REQUIRE(a[s].calibration.size() == b[s].calibration.size());
    REQUIRE(a[s].test.size() == b[s].test.size());
    for (std::size_t i = 0; i < a[s].calibration.size(); ++i)
      check_images_equal(a[s].calibration[i], b[s].calibration[i]);
    for (std::size_t i = 0; i < a[s].test.size(); ++i) check_images_equal(a[s].test[i], b[s].test[i]);
  }
}

/// Every image: gt keypoints in the image, p_cam = R p + t reproduces them, R a rotation, the object
/// origin at a distance in the scene range. Violations are counted (one CHECK each) to keep the
/// sanitizer runs fast.
void check_geometry(const EvaluationSplit& sp) {
  std::size_t images = 0, bad_rotation = 0, bad_distance = 0, behind = 0, bad_projection = 0, outside = 0;
  double worst_projection = 0.0;
  const auto check = [&](const EvaluationInstance& im) {
    ++images;
    REQUIRE(im.keypoints_3d.size() == im.keypoints_2d_gt.size());
    REQUIRE(im.predictions.size() == im.keypoints_2d_gt.size());
    const Eigen::Matrix3d RRt = im.pose_gt.R * im.pose_gt.R.transpose();
    bad_rotation +=
        !cp_test::near(RRt, Eigen::Matrix3d::Identity(), 1e-12) || std::abs(im.pose_gt.R.determinant() - 1.0) > 1e-12;
    const double d = im.pose_gt.t.norm();
    bad_distance += d < sp.scene.min_distance_m - 1e-12 || d > sp.scene.max_distance_m + 1e-12;
    for (std::size_t n = 0; n < im.keypoints_3d.size(); ++n) {
      const Eigen::Vector3d p = im.pose_gt.R * im.keypoints_3d[n] + im.pose_gt.t;
      if (!(p(2) > 0.0)) {
        ++behind;
        continue;
      }
      // The projection written out (not through PinholeCamera) so that the check is independent.
      const Eigen::Vector2d uv(sp.camera.fx() * p(0) / p(2) + sp.camera.cx(),
                               sp.camera.fy() * p(1) / p(2) + sp.camera.cy());
      const double err = cp_test::max_abs_diff(uv, im.keypoints_2d_gt[n]);
      worst_projection = std::max(worst_projection, err);
      bad_projection += err >= 1e-9;
      outside += uv(0) < 0.0 || uv(1) < 0.0 || uv(0) > sp.image_size(0) - 1.0 || uv(1) > sp.image_size(1) - 1.0;
    }
  };
  for (const EvaluationInstance& im : sp.calibration) check(im);
  for (const EvaluationInstance& im : sp.test) check(im);
  INFO(sp.name << ": " << images << " images, worst projection difference " << worst_projection << " px");
  CHECK(images == sp.calibration.size() + sp.test.size());
  CHECK(bad_rotation == 0);
  CHECK(bad_distance == 0);
  CHECK(behind == 0);
  CHECK(bad_projection == 0);
  CHECK(outside == 0);
}

}  // namespace

// ---------------------------------------------------------------------------------------------
// Embedded geometry.

TEST_CASE("embedded geometry equals data/ exactly", "[replica][data]") {
  const nlohmann::json kp = load_data("semantic_keypoints_3d_mm.json");
  const nlohmann::json speed = load_data("speed_tango_geometry.json");
  const nlohmann::json duck = load_data("lmo_duck_purse_instance.json");

  // LINEMOD camera (the duck instance's camera_K and image size).
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) CHECK(kLinemodK[r][c] == duck["camera_K"][r][c].get<double>());
  CHECK(kLinemodImageWidth == duck["image_size_px"][0].get<int>());
  CHECK(kLinemodImageHeight == duck["image_size_px"][1].get<int>());
  CHECK(linemod_camera().K() == Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor> >(&kLinemodK[0][0]));

  // LM-O keypoints: metres = file mm / 1000, bit for bit.
  const int ids[] = {1, 5, 6, 8, 9, 10, 11, 12};
  const char* names[] = {"ape", "can", "cat", "driller", "duck", "eggbox", "glue", "holepuncher"};
  REQUIRE(kLmoObjectCount == 8);
  for (std::size_t o = 0; o < kLmoObjectCount; ++o) {
    const LmoObjectGeometry& g = kLmoObjects[o];
    CHECK(g.bop_id == ids[o]);
    CHECK(std::string(g.name) == names[o]);
    const nlohmann::json& pts = kp["lmo"][std::to_string(g.bop_id)];
    REQUIRE(pts.size() == g.keypoint_count);
    const std::vector<Eigen::Vector3d> v = lmo_keypoints_m(g.bop_id);
    REQUIRE(v.size() == g.keypoint_count);
    for (std::size_t n = 0; n < g.keypoint_count; ++n)
      for (int c = 0; c < 3; ++c) {
        CHECK(g.keypoints_m[n][c] == pts[n][c].get<double>() / 1000.0);
        CHECK(v[n](c) == g.keypoints_m[n][c]);
      }
  }
  // The duck's keypoints in the duck instance file (already in metres there) agree to rounding.
  const nlohmann::json& duck_pts = duck["keypoints_3d_m"];
  REQUIRE(duck_pts.size() == lmo_object(9).keypoint_count);
  for (std::size_t n = 0; n < duck_pts.size(); ++n)
    for (int c = 0; c < 3; ++c)
      CHECK(lmo_object(9).keypoints_m[n][c] == Approx(duck_pts[n][c].get<double>()).margin(1e-15));

  // SPEED camera, Tango keypoints, error statistics.
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) CHECK(kSpeedK[r][c] == speed["camera_K"][r][c].get<double>());
  CHECK(kSpeedImageWidth == speed["image_size_px"][0].get<int>());
  CHECK(kSpeedImageHeight == speed["image_size_px"][1].get<int>());
  REQUIRE(speed["keypoints_3d_m"].size() == kTangoKeypointCount);
  for (std::size_t n = 0; n < kTangoKeypointCount; ++n)
    for (int c = 0; c < 3; ++c) CHECK(kTangoKeypointsM[n][c] == speed["keypoints_3d_m"][n][c].get<double>());
  const nlohmann::json& stats = speed["keypoint_error_stats_from_source"];
  REQUIRE(stats["mean"].size() == kTangoKeypointCount);
  REQUIRE(stats["std"].size() == kTangoKeypointCount);
  for (std::size_t n = 0; n < kTangoKeypointCount; ++n) {
    CHECK(kTangoKeypointErrorMeanPx[n] == stats["mean"][n].get<double>());
    CHECK(kTangoKeypointErrorStdPx[n] == stats["std"][n].get<double>());
  }
}

TEST_CASE("lmo_object rejects ids outside LM-O", "[replica][data]") {
  CHECK(lmo_object(9).keypoint_count == 9);
  CHECK(std::string(lmo_object(12).name) == "holepuncher");
  CHECK_THROWS_AS(lmo_object(2), conformal_pose::invalid_argument);
  CHECK_THROWS_AS(lmo_keypoints_m(0), conformal_pose::invalid_argument);
}

TEST_CASE("SPEED conventions: scalar-first active quaternion, p_cam = R p + t, on the 5 real images",
          "[replica][data]") {
  const nlohmann::json speed = load_data("speed_tango_geometry.json");
  const PinholeCamera<double> cam = speed_camera();
  const std::vector<Eigen::Vector3d> pts = tango_keypoints_m();  // the embedded figures
  REQUIRE(speed["real_images"].size() == 5);
  for (const nlohmann::json& img : speed["real_images"]) {
    const auto q = img["q_scalar_first"].get<std::vector<double> >();
    const auto t = img["t_m"].get<std::vector<double> >();
    const Eigen::Matrix3d R = Eigen::Quaterniond(q[0], q[1], q[2], q[3]).normalized().toRotationMatrix();
    Pose<double> pose;
    pose.R = R;
    pose.t = Eigen::Vector3d(t[0], t[1], t[2]);
    const nlohmann::json& kp = img["keypoints_2d_px"];
    REQUIRE(kp.size() == pts.size());
    double worst = 0.0, worst_passive = 0.0;
    std::vector<Eigen::Vector2d> gt;
    for (std::size_t n = 0; n < pts.size(); ++n) {
      const Eigen::Vector2d x(kp[n][0].get<double>(), kp[n][1].get<double>());
      gt.push_back(x);
      worst = std::max(worst, (cam(Eigen::Vector3d(pose.transform(pts[n]))) - x).norm());
      worst_passive = std::max(worst_passive, (cam(Eigen::Vector3d(R.transpose() * pts[n] + pose.t)) - x).norm());
    }
    INFO(img["filename"].get<std::string>());
    CHECK(worst < 0.01);
    CHECK(worst_passive > 10.0);  // the other convention is visibly wrong: the check discriminates
    CHECK(mean_reprojection_error_px(cam, pose, pts, gt) < 0.01);
  }
}

// ---------------------------------------------------------------------------------------------
// Random numbers and determinism.

TEST_CASE("PortableRandom: standard engine output and its own distributions", "[replica][rng]") {
  // C++ standard [rand.predef]: the 10000th output of a default-seeded mt19937_64 is 9981545732273789042.
  PortableRandom rng(5489u);
  std::uint64_t x = 0;
  for (int i = 0; i < 10000; ++i) x = rng.bits();
  CHECK(x == 9981545732273789042ull);

  PortableRandom r(cp_test::seed_from_test_name());
  const int n = 200000;
  double su = 0.0, sz = 0.0, sz2 = 0.0, sz4 = 0.0;
  int out_of_range = 0;
  for (int i = 0; i < n; ++i) {
    const double u = r.uniform01();
    out_of_range += u < 0.0 || u >= 1.0;
    su += u;
    const double z = r.normal();
    sz += z;
    sz2 += z * z;
    sz4 += z * z * z * z;
  }
  CHECK(out_of_range == 0);
  // CLT bounds at 5 standard errors: var(U) = 1/12, var(Z) = 1, var(Z^2) = 2, var(Z^4) = 96.
  CHECK(std::abs(su / n - 0.5) < 5.0 * std::sqrt(1.0 / 12.0 / n));
  CHECK(std::abs(sz / n) < 5.0 / std::sqrt(double(n)));
  CHECK(std::abs(sz2 / n - 1.0) < 5.0 * std::sqrt(2.0 / n));
  CHECK(std::abs(sz4 / n - 3.0) < 5.0 * std::sqrt(96.0 / n));
  std::vector<int> counts(7, 0);
  for (int i = 0; i < 70000; ++i) ++counts[static_cast<std::size_t>(r.index(7))];
  for (int c : counts) {
    const BinomialInterval ci = binomial_interval(static_cast<std::size_t>(c), 70000, 0.9999);
    CHECK(ci.contains(1.0 / 7.0));
  }
  CHECK_THROWS_AS(r.index(0), conformal_pose::invalid_argument);
}

TEST_CASE("replicas: same seed same data, different seed different data", "[replica]") {
  const std::uint64_t seed = cp_test::seed_from_test_name();
  const auto a = make_lmo_replica(seed, 4, 6);
  const auto b = make_lmo_replica(seed, 4, 6);
  check_splits_equal(a, b);
  const auto c = make_lmo_replica(seed + 1, 4, 6);
  REQUIRE(c.size() == a.size());
  for (std::size_t s = 0; s < a.size(); ++s) {
    CHECK(c[s].test[0].pose_gt.t != a[s].test[0].pose_gt.t);
    CHECK(c[s].calibration[0].predictions[0].mean() != a[s].calibration[0].predictions[0].mean());
    CHECK(c[s].test[0].miscalibration != a[s].test[0].miscalibration);
  }
  // An image depends on its index only, not on how many were asked for.
  const auto small = make_lmo_replica(seed, 2, 3);
  for (std::size_t s = 0; s < a.size(); ++s) {
    for (std::size_t i = 0; i < 2; ++i) check_images_equal(small[s].calibration[i], a[s].calibration[i]);
    for (std::size_t i = 0; i < 3; ++i) check_images_equal(small[s].test[i], a[s].test[i]);
  }
  // Calibration and test images are different draws.
  CHECK(a[0].calibration[0].pose_gt.t != a[0].test[0].pose_gt.t);

  const auto sa = make_speed_replica(seed, 24, 6);
  const auto sb = make_speed_replica(seed, 24, 6);
  check_splits_equal(sa, sb);
  const auto sc = make_speed_replica(seed ^ 0x5555, 24, 6);
  CHECK(sc[0].test[0].pose_gt.R != sa[0].test[0].pose_gt.R);
}

TEST_CASE("replica sizes, names and the sixfold split", "[replica]") {
  // The defaults are the paper's sizes; generating them in full (23312 images) is left to the evaluation
  // because it takes seconds under the sanitizers. The structure is checked on smaller sets.
  CHECK(kLmoCalibrationPerObject == 200);
  CHECK(kLmoTestPerObject == 1214);
  CHECK(kSpeedImages == 12000);
  CHECK(kSpeedFolds == 6);
  const std::uint64_t seed = cp_test::seed_from_test_name();
  const auto lmo = make_lmo_replica(seed, 3, 5);
  REQUIRE(lmo.size() == 8);
  const int ids[] = {1, 5, 6, 8, 9, 10, 11, 12};
  for (std::size_t s = 0; s < lmo.size(); ++s) {
    CHECK(lmo[s].object_id == ids[s]);
    CHECK(lmo[s].name == kLmoObjects[s].name);
    CHECK(lmo[s].calibration.size() == 3);
    CHECK(lmo[s].test.size() == 5);
    CHECK(lmo[s].image_size == Eigen::Vector2i(640, 480));
    CHECK(lmo[s].camera.K() == linemod_camera().K());
    CHECK(lmo[s].seed == seed);
    CHECK(lmo[s].test.back().keypoints_3d.size() == kLmoObjects[s].keypoint_count);
    CHECK(lmo[s].test.back().object_id == ids[s]);
    CHECK(lmo[s].test.back().index == 4);
  }

  // 6 folds of m = 20: fold f holds images [20 f, 20 f + 20), the first 10 calibration.
  const auto speed = make_speed_replica(seed, 120, 6);
  REQUIRE(speed.size() == 6);
  std::size_t wrong_index = 0;
  for (std::size_t f = 0; f < speed.size(); ++f) {
    CHECK(speed[f].name == "fold" + std::to_string(f));
    REQUIRE(speed[f].calibration.size() == 10);
    REQUIRE(speed[f].test.size() == 10);
    CHECK(speed[f].image_size == Eigen::Vector2i(1920, 1200));
    CHECK(speed[f].camera.K() == speed_camera().K());
    for (std::size_t i = 0; i < 10; ++i) {
      wrong_index += speed[f].calibration[i].index != 20 * f + i;
      wrong_index += speed[f].test[i].index != 20 * f + 10 + i;
    }
  }
  CHECK(wrong_index == 0);
  // An image is a function of its index: image 40 is fold 2's first of 6 x 20 and fold 1's first of 3 x 40 ...
  const auto speed3 = make_speed_replica(seed, 120, 3);
  check_images_equal(speed3[1].calibration[0], speed[2].calibration[0]);
  // ... and fold 1's 21st of 3 x 40 (a test image there) is image 60, fold 3's first (calibration) of 6 x 20.
  check_images_equal(speed3[1].test[0], speed[3].calibration[0]);
  // An odd fold size: the extra image goes to test.
  const auto odd = make_speed_replica(seed, 18, 2);
  CHECK(odd[0].calibration.size() == 4);
  CHECK(odd[0].test.size() == 5);

  CHECK_THROWS_AS(make_speed_replica(seed, 100, 6), conformal_pose::invalid_argument);
  CHECK_THROWS_AS(make_speed_replica(seed, 6, 6), conformal_pose::invalid_argument);
  CHECK_THROWS_AS(make_speed_replica(seed, 12, 0), conformal_pose::invalid_argument);
  CHECK_THROWS_AS(make_lmo_replica(seed, -1, 5), conformal_pose::invalid_argument);
  DetectorModel bad;
  bad.occlusion_probability = 1.5;
  CHECK_THROWS_AS(make_lmo_replica(seed, 1, 1, bad), conformal_pose::invalid_argument);
  bad = DetectorModel{};
  bad.max_aspect = 0.5;
  CHECK_THROWS_AS(bad.validate(), conformal_pose::invalid_argument);
  // SPEED's per-keypoint scales (11) do not fit an LM-O object.
  CHECK_THROWS_AS(make_lmo_replica(seed, 1, 1, DetectorModel::speed()), conformal_pose::invalid_argument);
}

TEST_CASE("replica geometry: keypoints in view, p_cam = R p + t, distances in range", "[replica]") {
  const std::uint64_t seed = cp_test::seed_from_test_name();
  for (const EvaluationSplit& sp : make_lmo_replica(seed, 20, 30)) check_geometry(sp);
  const auto speed = make_speed_replica(seed, 600, 6);
  for (const EvaluationSplit& sp : speed) check_geometry(sp);
  // The distance range is actually used: near and far objects both occur.
  double dmin = 1e9, dmax = 0.0;
  for (const EvaluationSplit& sp : speed)
    for (const EvaluationInstance& im : sp.test) {
      dmin = std::min(dmin, im.pose_gt.t.norm());
      dmax = std::max(dmax, im.pose_gt.t.norm());
    }
  CHECK(dmin < 8.0);
  CHECK(dmax > 25.0);
}

/// `m` without its whole-image errors (symmetric label shares kept), so that each keypoint's error is
/// its own; and with sigma_log_spread 0.3 so that the spread of sigma is tested too.
DetectorModel per_keypoint_errors_only(DetectorModel m) {
  m.sigma_log_spread = 0.3;
  m.image_errors = ImageErrors{};
  for (auto& [id, e] : m.image_errors_per_object) {
    (void)id;
    e = ImageErrors{0.0, 0.0, 0.0, e.symmetric_label_share};
  }
  return m;
}

TEST_CASE("LM-O detector: error scale, occlusion rate and anisotropy match the model", "[replica][statistics]") {
  const std::uint64_t seed = cp_test::seed_from_test_name();
  const DetectorModel model = per_keypoint_errors_only(DetectorModel::lmo());
  const auto splits = make_lmo_replica(seed, 40, 160, model);
  // u = e^T Sigma^-1 e / (2 m^2) ~ Exp(1) for a regular keypoint: mean 1, variance 1; P(u <= ln 10) = 0.9.
  std::size_t n = 0, inside90 = 0, occluded_images = 0, images = 0, occluded_kpts = 0;
  std::size_t too_anisotropic = 0, bad_occlusion_error = 0, bad_occluded_count = 0, miscal_changed = 0;
  double su = 0.0, sq = 0.0, sq2 = 0.0, slog = 0.0, slog_occluded = 0.0, max_aspect_seen = 1.0;
  std::vector<double> log_miscal;
  for (const EvaluationSplit& sp : splits) {
    const std::vector<double>& m = sp.test.front().miscalibration;
    for (double v : m) log_miscal.push_back(std::log(v));
    const auto visit = [&](const EvaluationInstance& im) {
      miscal_changed += im.miscalibration != m;  // fixed per object-keypoint
      ++images;
      int k = 0;
      // The detector aims at the keypoints of T_gt * S for its symmetric-label images (S = I otherwise).
      const conformal_pose::Pose<double>& S = sp.symmetry.transforms().at(im.predicted_equivalent);
      const conformal_pose::Pose<double> aimed{im.pose_gt.R * S.R, im.pose_gt.R * S.t + im.pose_gt.t};
      for (std::size_t j = 0; j < im.predictions.size(); ++j) {
        const Eigen::Vector2d target =
            im.predicted_equivalent == 0 ? im.keypoints_2d_gt[j] : sp.camera(aimed.transform(im.keypoints_3d[j]));
        const Eigen::Vector2d e = im.predictions[j].mean() - target;
        const Eigen::Matrix2d& S = im.predictions[j].cov();
        // ratio of principal stds = sqrt(l_max / l_min), eigenvalues of the 2x2 in closed form
        const double m2 = 0.5 * S.trace(),
                     h = std::sqrt(0.25 * (S(0, 0) - S(1, 1)) * (S(0, 0) - S(1, 1)) + S(0, 1) * S(0, 1));
        const double aspect = std::sqrt((m2 + h) / (m2 - h));
        too_anisotropic += aspect > model.max_aspect * (1.0 + 1e-9);
        max_aspect_seen = std::max(max_aspect_seen, aspect);
        if (im.occluded[j]) {
          ++k;
          slog_occluded += std::log(std::sqrt(std::sqrt(S.determinant())));
          bad_occlusion_error +=
              e.norm() < model.occlusion_error_min_px - 1e-9 || e.norm() > model.occlusion_error_max_px + 1e-9;
          continue;
        }
        const double u = e.dot(S.inverse() * e) / (2.0 * m[j] * m[j]);
        const double q = e.squaredNorm() / (m[j] * m[j] * S.trace());  // isotropic form, mean 1
        su += u;
        sq += q;
        sq2 += q * q;
        inside90 += u <= std::log(10.0) ? 1 : 0;
        slog += std::log(std::sqrt(std::sqrt(S.determinant())));
        ++n;
      }
      if (k > 0) {
        ++occluded_images;
        bad_occluded_count += k < model.occluded_min || k > model.occluded_max;
      }
      occluded_kpts += static_cast<std::size_t>(k);
    };
    for (const EvaluationInstance& im : sp.calibration) visit(im);
    for (const EvaluationInstance& im : sp.test) visit(im);
  }
  CHECK(too_anisotropic == 0);
  CHECK(bad_occlusion_error == 0);
  CHECK(bad_occluded_count == 0);
  CHECK(miscal_changed == 0);
  const double nn = static_cast<double>(n);
  INFO("regular keypoints " << n << ", occluded images " << occluded_images << " / " << images);
  CHECK(std::abs(su / nn - 1.0) < 5.0 / std::sqrt(nn));
  const double var_q = sq2 / nn - (sq / nn) * (sq / nn);
  CHECK(std::abs(sq / nn - 1.0) < 5.0 * std::sqrt(var_q / nn));
  CHECK(binomial_interval(inside90, n, 0.99999).contains(0.9));
  // predicted scale: log det(Sigma)^(1/4) ~ N(log 3, 0.3^2)
  CHECK(std::abs(slog / nn - std::log(model.sigma_median_px)) < 5.0 * model.sigma_log_spread / std::sqrt(nn));
  CHECK(binomial_interval(occluded_images, images, 0.99999).contains(model.occlusion_probability));
  // an occluded keypoint's predicted std is inflated: log det^(1/4) ~ N(log(3 * 3), 0.3^2)
  const double no = static_cast<double>(occluded_kpts);
  CHECK(std::abs(slog_occluded / no - std::log(model.sigma_median_px * model.occlusion_sigma_inflation)) <
        5.0 * model.sigma_log_spread / std::sqrt(no));
  CHECK(occluded_kpts > occluded_images);  // more than one keypoint in some occluded images
  CHECK(max_aspect_seen > 1.8);            // anisotropic covariances do occur
  // miscalibration: log m ~ N(0, 0.25^2) over the 76 object-keypoints, and not all equal to 1
  double sl = 0.0, sl2 = 0.0;
  for (double v : log_miscal) {
    sl += v;
    sl2 += v * v;
  }
  const double k = static_cast<double>(log_miscal.size());
  CHECK(std::abs(sl / k) < 5.0 * model.miscalibration_log_spread / std::sqrt(k));
  CHECK(std::sqrt(sl2 / k) > 0.5 * model.miscalibration_log_spread);
  CHECK(std::sqrt(sl2 / k) < 2.0 * model.miscalibration_log_spread);
  // Different objects get different factors.
  CHECK(splits[0].test[0].miscalibration[0] != splits[1].test[0].miscalibration[0]);
}

TEST_CASE("SPEED detector: per-keypoint scale from the source's error statistics, no occlusion",
          "[replica][statistics]") {
  const std::uint64_t seed = cp_test::seed_from_test_name();
  const DetectorModel model = per_keypoint_errors_only(DetectorModel::speed());
  REQUIRE(model.keypoint_sigma_median_px.size() == kTangoKeypointCount);
  CHECK(model.occlusion_probability == 0.0);
  const auto folds = make_speed_replica(seed, 1200, 6, model);
  const std::size_t K = kTangoKeypointCount;
  std::vector<double> su(K, 0.0), slog(K, 0.0);
  std::size_t images = 0;
  int occluded = 0;
  for (const EvaluationSplit& sp : folds)
    for (const auto* set : {&sp.calibration, &sp.test})
      for (const EvaluationInstance& im : *set) {
        ++images;
        for (std::size_t j = 0; j < K; ++j) {
          occluded += im.occluded[j];
          const Eigen::Vector2d e = im.predictions[j].mean() - im.keypoints_2d_gt[j];
          const Eigen::Matrix2d& S = im.predictions[j].cov();
          su[j] += e.dot(S.inverse() * e) / (2.0 * im.miscalibration[j] * im.miscalibration[j]);
          slog[j] += std::log(std::sqrt(std::sqrt(S.determinant())));
        }
      }
  REQUIRE(images == 1200);
  CHECK(occluded == 0);
  const double n = static_cast<double>(images);
  const double sqrt_half_pi = std::sqrt(std::acos(-1.0) / 2.0);
  for (std::size_t j = 0; j < K; ++j) {
    INFO("keypoint " << j);
    CHECK(std::abs(su[j] / n - 1.0) < 5.0 / std::sqrt(n));
    const double median = kTangoKeypointErrorMeanPx[j] / sqrt_half_pi;  // sigma such that E||e|| = file mean
    CHECK(model.keypoint_sigma_median_px[j] == Approx(median).epsilon(1e-14));
    CHECK(std::abs(slog[j] / n - std::log(median)) < 5.0 * model.sigma_log_spread / std::sqrt(n));
  }
}

TEST_CASE("whole-image errors: each image's keypoints move by one offset, scale and rotation of the model's spread",
          "[replica][statistics]") {
  // Per-keypoint errors made negligible and no occlusion, so that the predicted means are the true
  // keypoints under one 2-D similarity per image; fitted back in closed form (least squares over
  // complex numbers: y - c_y = a (x - c_x), a = s e^{i phi}) and compared with the model's spreads.
  DetectorModel model = DetectorModel::lmo();
  model.sigma_median_px = 1e-7;
  model.occlusion_probability = 0.0;
  model.image_errors_per_object.clear();
  model.image_errors = ImageErrors{5.0, 0.05, 4.0, 0.0};
  const ImageErrors duck{1.0, 0.01, 0.5, 0.0};  // an object's own entry overrides the default
  model.image_errors_per_object[9] = duck;
  const auto splits = make_lmo_replica(cp_test::seed_from_test_name(), 100, 300, model);
  for (const EvaluationSplit& sp : splits) {
    INFO(sp.name);
    const ImageErrors& e = sp.object_id == 9 ? duck : model.image_errors;
    double su = 0, su2 = 0, sl2 = 0, sp2 = 0, worst_fit = 0;
    std::size_t images = 0;
    for (const auto* part : {&sp.calibration, &sp.test})
      for (const EvaluationInstance& im : *part) {
        const std::size_t N = im.predictions.size();
        std::complex<double> cx = 0, cy = 0, num = 0;
        double den = 0;
        for (std::size_t n = 0; n < N; ++n) {
          cx += std::complex<double>(im.keypoints_2d_gt[n](0), im.keypoints_2d_gt[n](1));
          cy += std::complex<double>(im.predictions[n].mean()(0), im.predictions[n].mean()(1));
        }
        cx /= double(N);
        cy /= double(N);
        for (std::size_t n = 0; n < N; ++n) {
          const std::complex<double> x = std::complex<double>(im.keypoints_2d_gt[n](0), im.keypoints_2d_gt[n](1)) - cx;
          const std::complex<double> y = std::complex<double>(im.predictions[n].mean()(0), im.predictions[n].mean()(1)) - cy;
          num += std::conj(x) * y;
          den += std::norm(x);
        }
        const std::complex<double> a = num / den;
        for (std::size_t n = 0; n < N; ++n) {
          const std::complex<double> x = std::complex<double>(im.keypoints_2d_gt[n](0), im.keypoints_2d_gt[n](1)) - cx;
          const std::complex<double> y = std::complex<double>(im.predictions[n].mean()(0), im.predictions[n].mean()(1)) - cy;
          worst_fit = std::max(worst_fit, std::abs(y - a * x));
        }
        const std::complex<double> offset = cy - cx;
        su += offset.real() + offset.imag();
        su2 += std::norm(offset);
        sl2 += std::log(std::abs(a)) * std::log(std::abs(a));
        sp2 += std::arg(a) * std::arg(a);
        ++images;
      }
    const double n = double(images);
    CHECK(worst_fit < 1e-4);  // one similarity per image explains the predictions
    // Sample standard deviations within 15 % (their relative error is about 1/sqrt(2n) = 3 %).
    CHECK(std::abs(su / (2 * n)) < 5.0 * e.offset_px / std::sqrt(2 * n));
    CHECK(std::sqrt(su2 / (2 * n)) == Approx(e.offset_px).epsilon(0.15));
    CHECK(std::sqrt(sl2 / n) == Approx(e.scale_log_spread).epsilon(0.15));
    CHECK(std::sqrt(sp2 / n) * 180.0 / std::acos(-1.0) == Approx(e.rotation_deg).epsilon(0.15));
  }
}

TEST_CASE("DetectorModel::describe names every parameter", "[replica]") {
  const std::string d = DetectorModel::lmo().describe();
  for (const char* key : {"sigma_median_px = ", "sigma_log_spread", "max_aspect", "miscalibration_log_spread",
                          "occlusion_probability = 0.2", "occluded_min", "occluded_max", "occlusion_error_min_px",
                          "occlusion_error_max_px", "occlusion_sigma_inflation", "image_errors = offset_px",
                          "image_errors_per_object[10] = offset_px", "scale_log_spread", "rotation_deg",
                          "symmetric_label_share"})
    CHECK(d.find(key) != std::string::npos);
  CHECK(DetectorModel::speed().describe().find("keypoint_sigma_median_px =") != std::string::npos);
}
