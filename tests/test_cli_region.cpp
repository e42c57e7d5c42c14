// conformal-pose region and calibrate-pose: the JSON contract (docs/design.md section 4), the Jacobian
// checked end to end by central differences through the tool, and the error contract.
#include <cmath>
#include <fstream>

#include <Eigen/Core>
#include <Eigen/LU>
#include <nlohmann/json.hpp>

#include "cli_util.hpp"
#include "data_util.hpp"
#include "test_util.hpp"

using nlohmann::json;
using ojson = nlohmann::ordered_json;
using cp_test::require_cli_error;
using cp_test::run_cli;

namespace {
json duck_balls() {
  const json d = json::parse(cp_test::read_data("lmo_duck_purse_instance.json"));
  return json{{"camera_K", d["camera_K"]}, {"keypoints_3d_m", d["keypoints_3d_m"]}, {"keypoint_balls", d["keypoint_balls"]}};
}

// One object (8 keypoints, 10 cm) seen in random poses ~0.8 m away with Gaussian predictions.
struct SyntheticObject {
  std::vector<Eigen::Vector3d> points;
  explicit SyntheticObject(std::mt19937_64& rng) {
    std::uniform_real_distribution<double> u(-0.05, 0.05);
    for (int n = 0; n < 8; ++n) points.emplace_back(u(rng), u(rng), u(rng));
  }
  json base() const {
    json pts = json::array();
    for (const auto& p : points) pts.push_back({p.x(), p.y(), p.z()});
    return json{{"camera_K", {{572.4114, 0.0, 325.2611}, {0.0, 573.57043, 242.04899}, {0.0, 0.0, 1.0}}}, {"keypoints_3d_m", pts}};
  }
  /// predictions for a random pose; the pose as JSON in *pose_gt
  json observe(std::mt19937_64& rng, json* pose_gt = nullptr) const {
    const auto cam = cp_test::linemod_camera();
    std::normal_distribution<double> g(0.0, 1.0);
    conformal_pose::Pose<double> pose{cp_test::random_rotation(rng), Eigen::Vector3d(0.05 * g(rng), 0.05 * g(rng), 0.8)};
    json preds = json::array();
    for (std::size_t n = 0; n < points.size(); ++n) {
      const Eigen::Vector2d x = cam(Eigen::Vector3d(pose.transform(points[n])));
      const double sx = 2.0 + 0.2 * n, sy = 1.5;
      preds.push_back({{"mean", {x.x() + sx * g(rng), x.y() + sy * g(rng)}}, {"cov", {{sx * sx, 0.3}, {0.3, sy * sy}}}});
    }
    if (pose_gt) {
      json R = json::array();
      for (int r = 0; r < 3; ++r) R.push_back({pose.R(r, 0), pose.R(r, 1), pose.R(r, 2)});
      *pose_gt = {{"R", R}, {"t_m", {pose.t.x(), pose.t.y(), pose.t.z()}}};
    }
    return preds;
  }
};

json predictions_scene(std::mt19937_64& rng) {
  const SyntheticObject obj(rng);
  json in = obj.base();
  in["predictions"] = obj.observe(rng);
  return in;
}

std::string write_temp(const std::string& name, const std::string& text) {
  const std::string path = "/tmp/cp_test_" + name + "_" + std::to_string(cp_test::seed_from_test_name() % 100000) + ".json";
  std::ofstream(path) << text;
  return path;
}

Eigen::MatrixXd json_matrix(const json& m) {
  Eigen::MatrixXd M(m.size(), m.at(0).size());
  for (std::size_t r = 0; r < m.size(); ++r)
    for (std::size_t c = 0; c < m[r].size(); ++c) M(r, c) = m[r][c].get<double>();
  return M;
}

Eigen::VectorXd pose_vector(const json& out) {
  Eigen::VectorXd y(6);
  for (int i = 0; i < 3; ++i) y(i) = out["pose"]["euler_zyx_deg"][i].get<double>();
  for (int i = 0; i < 3; ++i) y(3 + i) = out["pose"]["t_m"][i].get<double>();
  return y;
}
}  // namespace

TEST_CASE("region on the real duck balls: fields, sizes, and the Jacobian by central differences through the tool", "[cli]") {
  const json in = duck_balls();
  const auto r = run_cli("region --rotation euler-zyx", in.dump());
  INFO(r.err);
  REQUIRE(r.exit_code == 0);
  const ojson out = ojson::parse(r.out);
  std::vector<std::string> keys;
  for (auto it = out.begin(); it != out.end(); ++it) keys.push_back(it.key());
  REQUIRE(keys == std::vector<std::string>{"pose", "gradient_norm", "jacobian", "pose_covariance", "rotation_region",
                                           "translation_region"});
  REQUIRE(out["jacobian"].size() == 6);
  REQUIRE(out["jacobian"][0].size() == 18);
  REQUIRE(out["gradient_norm"].get<double>() < 1e-7);  // the refiner's test is relative (pnp/refine.hpp)
  const auto& rr = out["rotation_region"];
  Eigen::Matrix3d S;
  for (int a = 0; a < 3; ++a)
    for (int b = 0; b < 3; ++b) S(a, b) = rr["shape"][a][b].get<double>();
  REQUIRE(rr["scale"].get<double>() == 1.0);
  REQUIRE(rr["volume_deg3"].get<double>() == Approx(4.0 / 3.0 * 3.14159265358979 * std::sqrt(S.determinant())).epsilon(1e-12));
  for (int a = 0; a < 3; ++a)
    for (int b = 0; b < 3; ++b) REQUIRE(out["pose_covariance"][a][b].get<double>() == Approx(S(a, b)).epsilon(1e-12));

  // d pose / d (u_n, v_n): move one ball centre by +-h, re-run the tool, difference the poses.
  const json jin = json::parse(r.out);
  const double h = 1e-3;
  double worst = 0.0, scale = 0.0;
  for (int n = 0; n < 9; ++n) {
    for (int c = 0; c < 2; ++c) {
      json plus = in, minus = in;
      plus["keypoint_balls"][n]["center_px"][c] = in["keypoint_balls"][n]["center_px"][c].get<double>() + h;
      minus["keypoint_balls"][n]["center_px"][c] = in["keypoint_balls"][n]["center_px"][c].get<double>() - h;
      const auto rp = run_cli("region --rotation euler-zyx", plus.dump());
      const auto rm = run_cli("region --rotation euler-zyx", minus.dump());
      REQUIRE(rp.exit_code == 0);
      REQUIRE(rm.exit_code == 0);
      const Eigen::VectorXd d = (pose_vector(json::parse(rp.out)) - pose_vector(json::parse(rm.out))) / (2 * h);
      for (int i = 0; i < 6; ++i) {
        const double Jc = jin["jacobian"][i][2 * n + c].get<double>();
        worst = std::max(worst, std::abs(d(i) - Jc));
        scale = std::max(scale, std::abs(Jc));
      }
    }
  }
  INFO("max |J_fd - J| = " << worst << " of max |J| = " << scale);
  REQUIRE(worst <= 1e-5 * scale);
}

TEST_CASE("region with predictions: --quantile, --calibration, linearized, pose-conformal from calibrate-pose", "[cli]") {
  auto rng = cp_test::rng_for_test();
  const json in = predictions_scene(rng);
  const auto unit = run_cli("region --quantile 3.0", in.dump());
  INFO(unit.err);
  REQUIRE(unit.exit_code == 0);
  const json u = json::parse(unit.out);
  const auto lin = run_cli("region --quantile 3.0 --region linearized", in.dump());
  REQUIRE(lin.exit_code == 0);
  const json l = json::parse(lin.out);
  // Recomputed from the printed Jacobian and the input covariances: the Mahalanobis keypoint region
  // at q is {x : |x - mu|_Sigma <= q}, shape S_n = q^2 Sigma_n. First that reading is confirmed on
  // the unit rule (pose_covariance = J blockdiag(S_n) J^T), then the linearized ellipsoid must
  // contain the Minkowski sum of the J_bn S_n J_bn^T in every sampled direction u, exactly by
  // support functions: sum_n sqrt(u^T Q_n u) <= sqrt(c u^T Q u), and nearly touch it (> 0.8).
  {
    const Eigen::MatrixXd J = json_matrix(l["jacobian"]);
    const std::size_t N = in["predictions"].size();
    REQUIRE(J.rows() == 6);
    REQUIRE(J.cols() == static_cast<Eigen::Index>(2 * N));
    REQUIRE(cp_test::near(J, json_matrix(u["jacobian"]), 1e-12));
    std::vector<Eigen::Matrix2d> S(N);
    Eigen::MatrixXd Sigma = Eigen::MatrixXd::Zero(6, 6);
    for (std::size_t n = 0; n < N; ++n) {
      S[n] = 9.0 * json_matrix(in["predictions"][n]["cov"]);
      Sigma += J.middleCols(2 * n, 2) * S[n] * J.middleCols(2 * n, 2).transpose();
    }
    REQUIRE(cp_test::near(Sigma, json_matrix(u["pose_covariance"]), 1e-9));
    auto urng = cp_test::rng_for_test("directions");
    std::normal_distribution<double> g(0.0, 1.0);
    for (int block = 0; block < 2; ++block) {
      const json& e = l[block == 0 ? "rotation_region" : "translation_region"];
      const Eigen::MatrixXd Q = e["scale"].get<double>() * json_matrix(e["shape"]);
      double worst = 0.0;
      for (int d = 0; d < 2000; ++d) {
        const Eigen::Vector3d v(g(urng), g(urng), g(urng));
        double h_sum = 0.0;
        for (std::size_t n = 0; n < N; ++n) {
          const Eigen::Matrix<double, 3, 2> Jb = J.block(3 * block, 2 * n, 3, 2);
          h_sum += std::sqrt(v.dot(Jb * S[n] * Jb.transpose() * v));
        }
        worst = std::max(worst, h_sum / std::sqrt(v.dot(Q * v)));
      }
      CAPTURE(block, worst);
      CHECK(worst <= 1.0 + 1e-6);  // the printed numbers carry ~1e-15 relative, the JSON round trip more
      CHECK(worst > 0.8);
    }
  }
  // Sigma_x scales with q^2, so the unit-rule volume scales with q^3.
  const json u2 = json::parse(run_cli("region --quantile 6.0", in.dump()).out);
  REQUIRE(u2["translation_region"]["volume_m3"].get<double>() ==
          Approx(8.0 * u["translation_region"]["volume_m3"].get<double>()).epsilon(1e-6));

  // A calibration file from `calibrate` gives the same as the quantile it contains.
  const std::string cal = write_temp("cal", R"({"epsilon":0.1,"score":"mahalanobis","rule":"exact","n":9,"rank":9,"quantile":3.0,"finite":true})");
  const json viaf = json::parse(run_cli("region --calibration " + cal, in.dump()).out);
  REQUIRE(viaf["translation_region"]["volume_m3"] == u["translation_region"]["volume_m3"]);
  require_cli_error(run_cli("region --calibration " + cal + " --score euclidean", in.dump()), "does not match");
  const std::string cal_inf = write_temp("calinf", R"({"epsilon":0.01,"score":"mahalanobis","rule":"exact","n":9,"rank":10,"quantile":null,"finite":false})");
  const json inf = json::parse(run_cli("region --calibration " + cal_inf, in.dump()).out);
  REQUIRE(inf["rotation_region"]["scale"].is_null());
  REQUIRE(inf["rotation_region"]["volume_deg3"].is_null());

}

TEST_CASE("calibrate-pose writes the file that region --region pose-conformal reads", "[cli]") {
  auto rng = cp_test::rng_for_test();
  const SyntheticObject obj(rng);
  json cal = obj.base();
  cal["instances"] = json::array();
  for (int i = 0; i < 59; ++i) {
    json pose_gt;
    const json preds = obj.observe(rng, &pose_gt);
    cal["instances"].push_back({{"predictions", preds}, {"pose_gt", pose_gt}});
  }
  const auto c = run_cli("calibrate-pose --epsilon 0.2 --quantile 3", cal.dump());
  INFO(c.err);
  REQUIRE(c.exit_code == 0);
  const json cj = json::parse(c.out);
  REQUIRE(cj["n"] == 59);
  REQUIRE(cj["finite"] == true);
  REQUIRE(cj["epsilon"] == 0.2);
  REQUIRE(cj["rotation_scale"].get<double>() > 0.0);
  REQUIRE(cj["translation_scale"].get<double>() > 0.0);
  const std::string file = write_temp("posecal", c.out);

  json in = obj.base();
  in["predictions"] = obj.observe(rng);
  const json unit = json::parse(run_cli("region --quantile 3", in.dump()).out);
  const auto pc = run_cli("region --quantile 3 --region pose-conformal --pose-calibration " + file, in.dump());
  INFO(pc.err);
  REQUIRE(pc.exit_code == 0);
  const json p = json::parse(pc.out);
  REQUIRE(p["rotation_region"]["scale"] == cj["rotation_scale"]);
  REQUIRE(p["translation_region"]["scale"] == cj["translation_scale"]);
  REQUIRE(p["rotation_region"]["volume_deg3"].get<double>() ==
          Approx(unit["rotation_region"]["volume_deg3"].get<double>() * std::pow(cj["rotation_scale"].get<double>(), 1.5)));
  // the scale belongs to the chart it was calibrated in
  require_cli_error(run_cli("region --quantile 3 --rotation euler-zyx --region pose-conformal --pose-calibration " + file, in.dump()),
                    "rotation: calibrated for 'tangent', not 'euler-zyx'");
  // too few instances for eps: infinite scales, reported as null, and an unbounded region
  json small = cal;
  small["instances"] = json(cal["instances"].begin(), cal["instances"].begin() + 3);
  const json sj = json::parse(run_cli("calibrate-pose --epsilon 0.2 --quantile 3", small.dump()).out);
  REQUIRE(sj["finite"] == false);
  REQUIRE(sj["rotation_scale"].is_null());
}

TEST_CASE("calibrate-pose writes the joint scales that region --region joint and joint-product read", "[cli][joint]") {
  auto rng = cp_test::rng_for_test();
  const SyntheticObject obj(rng);
  json cal = obj.base();
  cal["instances"] = json::array();
  for (int i = 0; i < 60; ++i) {
    json pose_gt;
    const json preds = obj.observe(rng, &pose_gt);
    cal["instances"].push_back({{"predictions", preds}, {"pose_gt", pose_gt}});
  }
  const auto c = run_cli("calibrate-pose --epsilon 0.2 --quantile 3", cal.dump());
  INFO(c.err);
  REQUIRE(c.exit_code == 0);
  const json cj = json::parse(c.out);
  REQUIRE(cj["joint_scale"].get<double>() > 0.0);
  REQUIRE(cj["joint_block_weights"].size() == 2);
  REQUIRE(cj["joint_product_scales"].size() == 2);
  const double jc = cj["joint_scale"].get<double>();
  const double wR = cj["joint_block_weights"][0].get<double>(), wt = cj["joint_block_weights"][1].get<double>();
  const std::string file = write_temp("jointcal", c.out);

  json in = obj.base();
  in["predictions"] = obj.observe(rng);
  const auto jr = run_cli("region --quantile 3 --region joint --pose-calibration " + file, in.dump());
  INFO(jr.err);
  REQUIRE(jr.exit_code == 0);
  const json j = json::parse(jr.out);
  REQUIRE(j.contains("joint_region"));
  const json& e = j["joint_region"];
  REQUIRE(e["center"].size() == 6);
  REQUIRE(e["shape"].size() == 6);
  REQUIRE(e["scale"].get<double>() == jc);
  Eigen::Matrix<double, 6, 6> S;
  for (int r = 0; r < 6; ++r)
    for (int k = 0; k < 6; ++k) S(r, k) = e["shape"][r][k].get<double>();
  const double pi = 3.14159265358979323846;
  REQUIRE(e["volume_deg3_m3"].get<double>() == Approx(pi * pi * pi / 6.0 * jc * jc * jc * std::sqrt(S.determinant())).epsilon(1e-6));
  for (int k = 0; k < 3; ++k) {
    REQUIRE(e["center"][k].get<double>() == j["rotation_region"]["center"][k].get<double>());
    REQUIRE(e["center"][3 + k].get<double>() == j["translation_region"]["center"][k].get<double>());
  }
  // the blocks are the 6-D region's shadows: block shape of pose_covariance, scale c w_b
  REQUIRE(j["rotation_region"]["scale"].get<double>() == Approx(jc * wR));
  REQUIRE(j["translation_region"]["scale"].get<double>() == Approx(jc * wt));
  REQUIRE(S(0, 0) == Approx(wR * j["pose_covariance"][0][0].get<double>()));
  REQUIRE(S(5, 5) == Approx(wt * j["pose_covariance"][5][5].get<double>()));

  const auto pr = run_cli("region --quantile 3 --region joint-product --pose-calibration " + file, in.dump());
  INFO(pr.err);
  REQUIRE(pr.exit_code == 0);
  const json p = json::parse(pr.out);
  REQUIRE_FALSE(p.contains("joint_region"));
  REQUIRE(p["rotation_region"]["scale"] == cj["joint_product_scales"][0]);
  REQUIRE(p["translation_region"]["scale"] == cj["joint_product_scales"][1]);

  require_cli_error(run_cli("region --quantile 3 --region joint", in.dump()), "--pose-calibration");
  require_cli_error(run_cli("region --quantile 3 --rotation euler-zyx --region joint --pose-calibration " + file, in.dump()),
                    "rotation: calibrated for 'tangent', not 'euler-zyx'");
  json old = cj;
  old.erase("joint_scale");
  require_cli_error(run_cli("region --quantile 3 --region joint --pose-calibration " + write_temp("oldcal", old.dump()), in.dump()),
                    "joint_scale: missing");
  // c was calibrated with the block weights: a file without them is refused, not read as (1, 1)
  json no_weights = cj;
  no_weights.erase("joint_block_weights");
  require_cli_error(run_cli("region --quantile 3 --region joint --pose-calibration " + write_temp("noweights", no_weights.dump()),
                            in.dump()),
                    "joint_block_weights: missing (calibrate-pose writes it) for region rule joint");
  // too few instances: null joint scales, unbounded regions reported with null scales, never NaN
  json small = cal;
  small["instances"] = json(cal["instances"].begin(), cal["instances"].begin() + 3);
  const auto sc = run_cli("calibrate-pose --epsilon 0.2 --quantile 3", small.dump());
  const json sj = json::parse(sc.out);
  REQUIRE(sj["joint_scale"].is_null());
  REQUIRE(sj["joint_product_scales"][0].is_null());
  const auto ur = run_cli("region --quantile 3 --region joint --pose-calibration " + write_temp("smallcal", sc.out), in.dump());
  INFO(ur.err);
  REQUIRE(ur.exit_code == 0);
  const json u = json::parse(ur.out);
  REQUIRE(u["joint_region"]["scale"].is_null());
  REQUIRE(u["joint_region"]["volume_deg3_m3"].is_null());
  REQUIRE(u["rotation_region"]["scale"].is_null());
}

TEST_CASE("region and calibrate-pose: bad input exits 2 naming the field", "[cli][errors]") {
  auto rng = cp_test::rng_for_test();
  const json in = predictions_scene(rng);
  json j = in;
  j.erase("camera_K");
  require_cli_error(run_cli("region --quantile 3", j.dump()), "camera_K: missing");
  j = in;
  j["camera_K"][1][0] = 5.0;
  require_cli_error(run_cli("region --quantile 3", j.dump()), "camera_K");
  j = in;
  j["keypoints_3d_m"] = json::array({{0, 0, 0}, {1, 0, 0}, {0, 1, 0}});
  require_cli_error(run_cli("region --quantile 3", j.dump()), "at least 4");
  j = in;
  j["predictions"].erase(0);
  require_cli_error(run_cli("region --quantile 3", j.dump()), "predictions: 7 keypoints");
  j = in;
  j["keypoint_balls"] = json::array();
  require_cli_error(run_cli("region --quantile 3", j.dump()), "exactly one");
  require_cli_error(run_cli("region", in.dump()), "--quantile or --calibration");
  require_cli_error(run_cli("region --quantile -1", in.dump()), "--quantile");
  require_cli_error(run_cli("region --quantile 3 --region pose-conformal", in.dump()), "--pose-calibration");
  require_cli_error(run_cli("region --quantile 3 --rotation quaternion", in.dump()), "--rotation");
  require_cli_error(run_cli("region --quantile 3 --loss quadratic --huber-delta 2", in.dump()),
                    "--huber-delta: only with loss huber (the loss is quadratic)");
  require_cli_error(run_cli("region --quantile 3 --loss huber --cauchy-scale 2", in.dump()),
                    "--cauchy-scale: only with loss cauchy (the loss is huber)");
  require_cli_error(run_cli("region --quantile 3 --huber-delta -1", in.dump()),
                    "--huber-delta: huber delta must be positive and finite (got -1)");
  require_cli_error(run_cli("region --quantile 3 --loss cauchy --cauchy-scale 0", in.dump()),
                    "--cauchy-scale: cauchy scale must be positive and finite (got 0)");
  require_cli_error(run_cli("region --quantile 3 --loss l1", in.dump()), "--loss: 'l1' is not one of huber|quadratic|cauchy");
  require_cli_error(run_cli("region --quantile 3 --region joints", in.dump()),
                    "--region: 'joints' is not one of unit|linearized|pose-conformal|joint|joint-product");
  require_cli_error(run_cli("region --quantile 3 --calibration /nonexistent.json", in.dump()), "give one");
  require_cli_error(run_cli("region --calibration /nonexistent.json", in.dump()), "cannot open");
  j = in;
  j["predictions"][3]["cov"] = {{1.0, 0.0}, {0.0, -1.0}};
  require_cli_error(run_cli("region --quantile 3", j.dump()), "predictions[3].cov");
  // the whole object behind the camera: the pose cannot be estimated, the tool says why
  j = in;
  for (auto& p : j["predictions"]) p["mean"] = {-1e7, 5e6};
  const auto behind = run_cli("region --quantile 3", j.dump());
  REQUIRE(behind.exit_code == 2);
  REQUIRE(behind.out.empty());
  json bad_pose = {{"camera_K", in["camera_K"]}, {"keypoints_3d_m", in["keypoints_3d_m"]},
                   {"instances", {{{"predictions", in["predictions"]}, {"pose_gt", {{"R", {{1, 0, 0}, {0, 1, 0}, {0, 0, 2}}}, {"t_m", {0, 0, 1}}}}}}}};
  require_cli_error(run_cli("calibrate-pose --quantile 3", bad_pose.dump()), "instances[0].pose_gt.R: not a rotation");
  bad_pose["instances"] = json::array();
  require_cli_error(run_cli("calibrate-pose --quantile 3", bad_pose.dump()), "instances: empty");
}
