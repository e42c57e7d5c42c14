// Symmetric objects (rotation/symmetry.hpp): the group's construction, the equivalent poses and
// keypoints, and the calibrations that score the min over the equivalents. The coverage tests
// simulate a detector that, on half of the images, predicts the keypoints of the symmetric
// equivalent instead of the annotated pose: scored against the annotation alone the regions must
// grow to the flip distance; scored against the nearest equivalent, "some equivalent is covered"
// lies in the conformal band. One test instance per fresh calibration set, as in test_joint_region.
#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <vector>

#include <Eigen/Core>
#include <catch2/catch.hpp>

#include "conformal_pose/calibration/keypoint_calibrator.hpp"
#include "conformal_pose/calibration/pose_scale_calibration.hpp"
#include "conformal_pose/camera/pinhole.hpp"
#include "conformal_pose/propagation/pose_region.hpp"
#include "conformal_pose/rotation/so3.hpp"
#include "conformal_pose/rotation/symmetry.hpp"
#include "coverage_util.hpp"
#include "test_util.hpp"

namespace cp = conformal_pose;

namespace {

const double kPi = 3.14159265358979323846;

cp::Pose<double> turn_about_z(double angle_rad) {
  return cp::Pose<double>{cp::so3_exp(Eigen::Vector3d(0, 0, angle_rad)), Eigen::Vector3d::Zero()};
}

// An eggbox-like object: keypoints in pairs (x, y, z) and (-x, -y, z), so a half turn about z maps
// the set onto itself with the pairs swapped.
std::vector<Eigen::Vector3d> symmetric_object() {
  return {{0.04, 0.01, 0.0}, {-0.04, -0.01, 0.0}, {0.02, -0.03, 0.02}, {-0.02, 0.03, 0.02},
          {0.01, 0.02, 0.05}, {-0.01, -0.02, 0.05}};
}

}  // namespace

TEST_CASE("symmetry group: identity first, discrete and continuous symmetries composed, bad input refused",
          "[symmetry]") {
  const cp::SymmetryGroup trivial;
  REQUIRE(trivial.size() == 1);
  CHECK(trivial.trivial());
  CHECK(trivial.transforms()[0].R == Eigen::Matrix3d::Identity());
  CHECK(trivial.transforms()[0].t == Eigen::Vector3d::Zero());

  // A half turn about z: two elements, the second diag(-1, -1, 1).
  const cp::SymmetryGroup flip({turn_about_z(kPi)}, {});
  REQUIRE(flip.size() == 2);
  CHECK_FALSE(flip.trivial());
  CHECK((flip.transforms()[1].R - Eigen::Vector3d(-1, -1, 1).asDiagonal().toDenseMatrix()).norm() < 1e-12);

  // A continuous symmetry about an axis through an offset: the BOP rule's K steps, every one a
  // rotation by a multiple of 2 pi / K that fixes the points of the axis.
  CHECK(cp::SymmetryGroup::continuous_steps(0.01) == 315);
  CHECK(cp::SymmetryGroup::continuous_steps(0.5) == 7);
  CHECK(cp::SymmetryGroup::continuous_steps(1.0) == 4);
  cp::ContinuousSymmetry about;
  about.axis = Eigen::Vector3d(0, 0, 2.0);  // normalised on use
  about.offset_m = Eigen::Vector3d(0.01, -0.02, 0.0);
  cp::SymmetryOptions coarse;
  coarse.max_step = 0.5;
  const cp::SymmetryGroup cont({}, {about}, coarse);
  REQUIRE(cont.size() == 7);
  for (std::size_t k = 0; k < cont.size(); ++k) {
    const cp::Pose<double>& s = cont.transforms()[k];
    INFO("step " << k);
    CHECK(cp::is_rotation(s.R));
    CHECK(cp::rotation_angle(s.R, Eigen::Matrix3d(Eigen::Matrix3d::Identity())) ==
          Approx(std::min(double(k), 7.0 - double(k)) * 2 * kPi / 7).margin(1e-12));
    for (double z : {-0.3, 0.0, 0.7}) {
      const Eigen::Vector3d on_axis = about.offset_m + Eigen::Vector3d(0, 0, z);
      CHECK((s.transform(on_axis) - on_axis).norm() < 1e-12);
    }
  }
  // Discrete times continuous: every product C * D, the identity once, first.
  const cp::SymmetryGroup both({turn_about_z(kPi)}, {about}, coarse);
  REQUIRE(both.size() == 14);
  CHECK(both.transforms()[0].R == Eigen::Matrix3d::Identity());
  const cp::Pose<double>& C = cont.transforms()[3];
  const cp::Pose<double>& D = flip.transforms()[1];
  const cp::Pose<double>& CD = both.transforms()[3 * 2 + 1];
  const Eigen::Vector3d p(0.03, -0.01, 0.02);
  CHECK((CD.transform(p) - C.transform(D.transform(p))).norm() < 1e-15);

  // Bad input, each named.
  cp::Pose<double> scaled = turn_about_z(0.3);
  scaled.R *= 1.01;
  CHECK_THROWS_WITH(cp::SymmetryGroup({scaled}, {}), Catch::Contains("discrete transform 0") && Catch::Contains("not a rotation"));
  cp::Pose<double> nan_t = turn_about_z(0.3);
  nan_t.t.x() = std::numeric_limits<double>::quiet_NaN();
  CHECK_THROWS_WITH(cp::SymmetryGroup({turn_about_z(kPi), nan_t}, {}), Catch::Contains("discrete transform 1"));
  cp::ContinuousSymmetry zero_axis;
  zero_axis.axis.setZero();
  CHECK_THROWS_WITH(cp::SymmetryGroup({}, {about, zero_axis}), Catch::Contains("continuous symmetry 1"));
  for (double bad : {0.0, -0.1, 1.5, std::numeric_limits<double>::quiet_NaN()}) {
    cp::SymmetryOptions o;
    o.max_step = bad;
    CHECK_THROWS_AS(cp::SymmetryGroup({}, {about}, o), cp::invalid_argument);
  }
  // BOP's 4x4 form: the last row and the rotation are checked, the message says where.
  Eigen::Matrix4d M = Eigen::Matrix4d::Identity();
  M.topLeftCorner<3, 3>() = turn_about_z(kPi).R;
  M.topRightCorner<3, 1>() = Eigen::Vector3d(0.001, 0, 0);
  const cp::Pose<double> from_m = cp::symmetry_from_matrix(M, "obj 10");
  CHECK(from_m.t == Eigen::Vector3d(0.001, 0, 0));
  Eigen::Matrix4d last_row = M;
  last_row(3, 2) = 0.5;
  CHECK_THROWS_WITH(cp::symmetry_from_matrix(last_row, "obj 10: symmetries_discrete[0]"),
                    Catch::Contains("obj 10: symmetries_discrete[0]") && Catch::Contains("last row"));
  Eigen::Matrix4d reflection = M;
  reflection(0, 0) = 1.0;  // det -1
  CHECK_THROWS_WITH(cp::symmetry_from_matrix(reflection, "obj 11"), Catch::Contains("not a rotation"));
}

TEST_CASE("symmetry: equivalent poses act on object points as T * S, and their keypoints are the swapped set",
          "[symmetry]") {
  auto rng = cp_test::rng_for_test();
  std::normal_distribution<double> g(0.0, 1.0);
  const cp::SymmetryGroup flip({turn_about_z(kPi)}, {});
  const cp::Pose<double> truth{cp::so3_exp(Eigen::Vector3d(0.3, -0.2, 0.5)), Eigen::Vector3d(0.02, -0.01, 0.7)};
  const std::vector<cp::Pose<double>> poses = flip.equivalent_poses(truth);
  REQUIRE(poses.size() == 2);
  CHECK(poses[0].R == truth.R);
  CHECK(poses[0].t == truth.t);
  for (int i = 0; i < 10; ++i) {
    const Eigen::Vector3d p(g(rng), g(rng), g(rng));
    CHECK((poses[1].transform(p) - truth.transform(flip.transforms()[1].transform(p))).norm() < 1e-14);
  }
  // The object's keypoint pairs swap under the half turn, so the equivalent's keypoints are the
  // annotated ones with each pair swapped.
  const cp::PinholeCamera<double> camera(572.4, 573.6, 325.3, 242.0);
  const std::vector<Eigen::Vector3d> object = symmetric_object();
  const auto eq = cp::equivalent_keypoints(camera, object, truth, flip);
  REQUIRE(eq.size() == 1);
  REQUIRE(eq[0].size() == object.size());
  for (std::size_t n = 0; n < object.size(); ++n)
    CHECK((eq[0][n] - camera(truth.transform(object[n ^ 1]))).norm() < 1e-9);
  // An equivalent that puts a keypoint behind the camera cannot be seen: it is left out.
  const cp::SymmetryGroup tumble({cp::Pose<double>{cp::so3_exp(Eigen::Vector3d(kPi, 0, 0)), Eigen::Vector3d(0, 0, -2.0)}}, {});
  CHECK(cp::equivalent_keypoints(camera, object, truth, tumble).empty());
  // Errors against the nearest equivalent: zero for an estimate at the flipped pose.
  const cp::SymmetricPoseError at_flip = cp::symmetric_pose_error(poses[1], truth, flip);
  CHECK(at_flip.rotation_deg < 1e-6);
  CHECK(at_flip.translation_m < 1e-15);
  const cp::SymmetricPoseError plain = cp::symmetric_pose_error(poses[1], truth, cp::SymmetryGroup());
  CHECK(plain.rotation_deg == Approx(180.0).margin(1e-6));
}

// 200 calibration images and 1 test image per repetition, eps 0.1: with half the images predicting
// the swapped keypoint set, the annotated-only score needs regions that reach across the object;
// the symmetric score does not, and its "some equivalent covered" lies in the band.
TEST_CASE("symmetric keypoint calibration: flipped detections covered in the band, plain regions grow to the flip",
          "[symmetry][coverage]") {
  auto rng = cp_test::rng_for_test();
  std::normal_distribution<double> g(0.0, 1.0);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  const cp::PinholeCamera<double> camera(572.4, 573.6, 325.3, 242.0);
  const std::vector<Eigen::Vector3d> object = symmetric_object();
  const cp::SymmetryGroup flip({turn_about_z(kPi)}, {});
  const Eigen::Matrix2d cov = (Eigen::Matrix2d() << 4.0, 1.0, 1.0, 2.0).finished();
  const Eigen::Matrix2d L = cov.llt().matrixL();
  auto draw = [&](bool with_equivalents) {
    const cp::Pose<double> truth{cp::so3_exp(Eigen::Vector3d(0.4 * g(rng), 0.4 * g(rng), kPi * u(rng))),
                                 Eigen::Vector3d(0.05 * g(rng), 0.05 * g(rng), 0.8)};
    cp::CalibrationInstance<double> inst;
    for (const Eigen::Vector3d& p : object) inst.keypoints_gt.push_back(camera(truth.transform(p)));
    const auto eq = cp::equivalent_keypoints(camera, object, truth, flip);
    const auto& seen = (u(rng) < 0.5 && !eq.empty()) ? eq[0] : inst.keypoints_gt;  // the detector's choice
    for (const Eigen::Vector2d& x : seen) inst.predictions.emplace_back(x + L * Eigen::Vector2d(g(rng), g(rng)), cov);
    if (with_equivalents) inst.keypoints_gt_equivalents = eq;
    return inst;
  };
  const double eps = 0.1;
  const std::size_t m = 50, reps = 3000;
  const cp::KeypointCalibrator<cp::MahalanobisScore> calibrator(eps);
  std::size_t covered = 0;
  double q_sym = 0.0, q_plain = 0.0;
  for (std::size_t rep = 0; rep < reps; ++rep) {
    std::vector<cp::CalibrationInstance<double>> cal;
    for (std::size_t i = 0; i < m; ++i) cal.push_back(draw(true));
    const cp::ConformalQuantile<double> q = calibrator.calibrate(cal);
    const cp::CalibrationInstance<double> test = draw(true);
    const cp::KeypointRegions<double> regions = calibrator.regions(test.predictions, q);
    bool any = cp::all_contained(regions, test.keypoints_gt);
    for (const auto& eq : test.keypoints_gt_equivalents) any = any || cp::all_contained(regions, eq);
    covered += any ? 1 : 0;
    if (rep < 20) {  // the regions' size with and without the equivalents, on the same instances
      std::vector<cp::CalibrationInstance<double>> plain = cal;
      for (auto& c : plain) c.keypoints_gt_equivalents.clear();
      q_sym += q.quantile / 20;
      q_plain += calibrator.calibrate(plain).quantile / 20;
    }
  }
  cp_test::check_in_band(covered, reps, eps, m, "some equivalent's keypoints all inside");
  INFO("mean quantile: symmetric " << q_sym << ", annotated only " << q_plain);
  CHECK(q_plain > 5.0 * q_sym);
  // Without symmetric detections nothing changes: the same set with and without equivalents that
  // never win gives the same quantile, bit for bit (a trivial group adds none at all).
  std::vector<cp::CalibrationInstance<double>> cal;
  for (std::size_t i = 0; i < m; ++i) cal.push_back(draw(false));
  std::vector<cp::CalibrationInstance<double>> with_far = cal;
  for (auto& c : with_far) {
    std::vector<Eigen::Vector2d> far = c.keypoints_gt;
    for (auto& x : far) x += Eigen::Vector2d(1e4, 1e4);
    c.keypoints_gt_equivalents.push_back(far);
  }
  CHECK(calibrator.calibrate(with_far).quantile == calibrator.calibrate(cal).quantile);
}

namespace {

// A pose calibration record of a symmetric object: the detector's pose error d ~ N(0, S) is small
// against the equivalent it locked onto; on half the records that is not the annotated pose, whose
// error is then d + F (the flip offset).
cp::PoseCalibrationRecord flipped_record(std::mt19937_64& rng, bool with_equivalents) {
  std::normal_distribution<double> g(0.0, 1.0);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  cp::PoseCalibrationRecord r;
  r.valid = true;
  r.shape_rotation = Eigen::Vector3d(1.0, 2.0, 0.5).asDiagonal();  // deg^2
  r.shape_translation = Eigen::Vector3d(4e-6, 1e-6, 9e-6).asDiagonal();  // m^2
  cp::Vector6d d;
  d << 1.3 * g(rng), 1.3 * std::sqrt(2.0) * g(rng), 1.3 * std::sqrt(0.5) * g(rng), 2.6e-3 * g(rng), 1.3e-3 * g(rng),
      3.9e-3 * g(rng);
  cp::Vector6d F;
  F << 0.0, 0.0, 180.0, 0.02, -0.01, 0.0;
  const bool flipped = u(rng) < 0.5;
  const cp::Vector6d annotated = flipped ? cp::Vector6d(d + F) : d;
  r.error_rotation = annotated.head<3>();
  r.error_translation = annotated.tail<3>();
  if (with_equivalents) r.equivalent_errors.push_back(flipped ? d : cp::Vector6d(d - F));
  return r;
}

double quad(const Eigen::Matrix3d& S, const Eigen::Vector3d& e) { return e.dot(S.inverse() * e); }

}  // namespace

// Membership written out here, against the calibrations' scales: per block for pose-conformal (each
// block may be covered by a different equivalent), one equivalent in both blocks for joint-product,
// one in the 6-D form for joint.
TEST_CASE("symmetric pose calibration: pose-conformal, joint and joint-product cover some equivalent in the band",
          "[symmetry][coverage]") {
  auto rng = cp_test::rng_for_test();
  const std::size_t m = 10, reps = 4000;
  for (double eps : {0.1, 0.3}) {
    std::size_t rot = 0, trans = 0, product = 0, joint = 0;
    for (std::size_t rep = 0; rep < reps; ++rep) {
      std::vector<cp::PoseCalibrationRecord> cal;
      for (std::size_t i = 0; i < 2 * m; ++i) cal.push_back(flipped_record(rng, true));
      const cp::PoseCalibrationRecord test = flipped_record(rng, true);
      const std::vector<cp::PoseCalibrationRecord> first(cal.begin(), cal.begin() + m);
      const cp::PoseScaleCalibration blocks = cp::calibrate_pose_scales(first, eps);
      const cp::JointProductCalibration jp = cp::calibrate_joint_product_scales(cal, eps);
      const cp::JointScaleCalibration j = cp::calibrate_joint_scale(cal, eps);
      std::vector<cp::Vector6d> errors{test.error()};
      errors.insert(errors.end(), test.equivalent_errors.begin(), test.equivalent_errors.end());
      bool r_in = false, t_in = false, p_in = false, j_in = false;
      const double wR = std::sqrt(j.parameters.rotation_weight), wt = std::sqrt(j.parameters.translation_weight);
      for (const cp::Vector6d& e : errors) {
        const double sR = quad(test.shape_rotation, e.head<3>()), st = quad(test.shape_translation, e.tail<3>());
        r_in = r_in || sR <= blocks.scales.rotation;
        t_in = t_in || st <= blocks.scales.translation;
        p_in = p_in || (sR <= jp.scales.rotation && st <= jp.scales.translation);
        j_in = j_in || sR / (wR * wR) + st / (wt * wt) <= j.parameters.scale;  // block-diagonal shape
      }
      rot += r_in;
      trans += t_in;
      product += p_in;
      joint += j_in;
    }
    cp_test::check_in_band(rot, reps, eps, m, "pose-conformal rotation, some equivalent");
    cp_test::check_in_band(trans, reps, eps, m, "pose-conformal translation, some equivalent");
    cp_test::check_in_band(product, reps, eps, m, "joint-product, one equivalent in both blocks");
    cp_test::check_in_band(joint, reps, eps, m, "joint, one equivalent in the 6-D region");
  }
  // Annotated-only scoring reaches its level by growing: its rotation scale covers the flip.
  std::vector<cp::PoseCalibrationRecord> sym, plain;
  for (int i = 0; i < 200; ++i) {
    auto r = flipped_record(rng, true);
    sym.push_back(r);
    r.equivalent_errors.clear();
    plain.push_back(r);
  }
  const double c_sym = cp::calibrate_pose_scales(sym, 0.1).scales.rotation;
  const double c_plain = cp::calibrate_pose_scales(plain, 0.1).scales.rotation;
  INFO("rotation scale: symmetric " << c_sym << ", annotated only " << c_plain);
  CHECK(c_plain > 100.0 * c_sym);
}

// Two equivalents that each hold one block: per block both are small, but no one equivalent holds
// both, so JointProduct's score is the min over equivalents of the max, not the max of the minima.
// Checked against a brute-force sort of scores computed here.
TEST_CASE("symmetric joint-product: one equivalent must hold both blocks, by a brute-force quantile",
          "[symmetry]") {
  auto rng = cp_test::rng_for_test();
  std::normal_distribution<double> g(0.0, 1.0);
  std::vector<cp::PoseCalibrationRecord> records;
  for (int i = 0; i < 41; ++i) {
    cp::PoseCalibrationRecord r;
    r.valid = true;
    r.shape_rotation = Eigen::Matrix3d::Identity();
    r.shape_translation = 1e-6 * Eigen::Matrix3d::Identity();
    const double a = 1.0 + 0.2 * g(rng), b = 20.0 + g(rng);
    r.error_rotation = Eigen::Vector3d(a, 0, 0);  // small rotation error, large translation error
    r.error_translation = Eigen::Vector3d(b * 1e-3, 0, 0);
    cp::Vector6d other;  // the other way round
    other << b, 0, 0, a * 1e-3, 0, 0;
    r.equivalent_errors.push_back(other);
    records.push_back(r);
  }
  const double eps = 0.2;
  const cp::JointProductCalibration c = cp::calibrate_joint_product_scales(records, eps);
  std::vector<double> u;
  for (std::size_t i = c.held_out; i < records.size(); ++i) {
    const cp::PoseCalibrationRecord& r = records[i];
    const double s1 = std::max(r.error_rotation.squaredNorm() / c.normalization_rotation,
                               r.error_translation.squaredNorm() / 1e-6 / c.normalization_translation);
    const cp::Vector6d& e = r.equivalent_errors[0];
    const double s2 = std::max(e.head<3>().squaredNorm() / c.normalization_rotation,
                               e.tail<3>().squaredNorm() / 1e-6 / c.normalization_translation);
    u.push_back(std::min(s1, s2));
  }
  std::sort(u.begin(), u.end());
  const std::size_t n = u.size(), k = static_cast<std::size_t>(std::ceil((n + 1) * (1 - eps) - 1e-9));
  REQUIRE(k <= n);
  CHECK(c.quantile.quantile == Approx(u[k - 1]).epsilon(1e-12));
  // The max of the per-block minima would be far smaller: both blocks' minima are about 1.
  CHECK(c.quantile.quantile > 50.0);
}

TEST_CASE("symmetric pose records and coverage: a trivial group gives today's record and scales bit for bit",
          "[symmetry]") {
  // A hand-made Tangent region about a pose, and a truth whose half-turn equivalent is the estimate.
  cp::PoseRegion<cp::Tangent> region;
  region.status = cp::PoseRegionStatus::Success;
  region.rule = cp::RegionRule::Unit;
  region.pose = cp::Pose<double>{cp::so3_exp(Eigen::Vector3d(0.1, 0.2, 0.3)), Eigen::Vector3d(0.0, 0.0, 0.8)};
  region.rotation.shape = Eigen::Matrix3d::Identity();  // deg^2
  region.rotation.scale = 4.0;
  region.translation.shape = 1e-6 * Eigen::Matrix3d::Identity();  // m^2
  region.translation.scale = 4.0;
  region.covariance.setZero();
  region.covariance.topLeftCorner<3, 3>() = region.rotation.shape;
  region.covariance.bottomRightCorner<3, 3>() = region.translation.shape;
  const cp::SymmetryGroup flip({turn_about_z(kPi)}, {});
  const cp::Pose<double> truth = flip.equivalent_poses(region.pose)[1];  // the estimate, flipped
  CHECK_FALSE(region.contains(truth));
  const cp::EquivalentCoverage c = cp::covers_equivalent(region, truth, flip);
  CHECK(c.rotation);
  CHECK(c.translation);
  CHECK(c.pose);
  const cp::EquivalentCoverage none = cp::covers_equivalent(region, truth, cp::SymmetryGroup());
  CHECK_FALSE(none.rotation);
  CHECK(none.translation);  // the half turn about the object's origin leaves t alone
  CHECK_FALSE(none.pose);

  // The record against the group: the equivalent's error is ~0, so its scores are ~0.
  const cp::PoseCalibrationRecord rec = cp::make_pose_calibration_record(region, truth, flip);
  REQUIRE(rec.equivalent_errors.size() == 1);
  CHECK(rec.equivalent_errors[0].norm() < 1e-9);
  CHECK(rec.error_rotation.norm() == Approx(180.0).epsilon(1e-9));
  // A trivial group: the plain record, and scales identical to the bit on a set of such records.
  std::vector<cp::PoseCalibrationRecord> a, b;
  for (int i = 0; i < 60; ++i) {
    const cp::Pose<double> t{cp::so3_exp(Eigen::Vector3d(0.02 * i - 0.5, 0.01 * i, 0.3)), Eigen::Vector3d(1e-3 * i, 0, 0.8)};
    a.push_back(cp::make_pose_calibration_record(region, t));
    b.push_back(cp::make_pose_calibration_record(region, t, cp::SymmetryGroup()));
    CHECK(b.back().equivalent_errors.empty());
  }
  const cp::PoseScaleCalibration ca = cp::calibrate_pose_scales(a, 0.2), cb = cp::calibrate_pose_scales(b, 0.2);
  CHECK(ca.scales.rotation == cb.scales.rotation);
  CHECK(ca.scales.translation == cb.scales.translation);
  CHECK(ca.joint.parameters.scale == cb.joint.parameters.scale);
  CHECK(ca.joint_product.scales.rotation == cb.joint_product.scales.rotation);
  CHECK(ca.joint_product.scales.translation == cb.joint_product.scales.translation);
}
