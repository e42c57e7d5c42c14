// The batch pool under concurrency (pipeline/batch.hpp, pipeline/correspondence_batch.hpp): results
// that do not depend on the thread count, and the access pattern of the Python bindings, which
// release the GIL: several threads calling one const estimator's batch and the correspondence batch
// at once. tools/run-tests.sh also runs this program under ThreadSanitizer.
#include <cstddef>
#include <cstdint>
#include <random>
#include <thread>
#include <vector>

#include "conformal_pose/pipeline/batch.hpp"
#include "conformal_pose/pipeline/correspondence_batch.hpp"
#include "conformal_pose/pipeline/pose_estimator.hpp"
#include "conformal_pose/pnp/initializers.hpp"
#include "batch_buffers.hpp"
#include "test_util.hpp"

namespace cp = conformal_pose;

namespace {

using Estimator = cp::PoseEstimator<cp::PinholeObjective<cp::HuberLoss>, cp::EpnpInitializer>;

/// B images of one object: predictions [B][N][2], [B][N][2][2], and raw correspondences of per-item
/// geometry for the correspondence batch.
struct Data {
  std::size_t B = 0, N = 0;
  cp::PinholeCamera<double> camera = cp_test::linemod_camera();
  std::vector<Eigen::Vector3d> object;
  std::vector<double> means, covs, x3d, K;
};

Data make_data(std::size_t B, std::size_t N, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> g(0.0, 1.5);
  Data d;
  d.B = B;
  d.N = N;
  for (std::size_t i = 0; i < B; ++i) {
    const cp_test::Scene s = cp_test::random_scene(rng, static_cast<int>(N), d.camera);
    if (i == 0) d.object = s.points_obj;
    // the same object in every image: re-project it at this image's pose
    for (std::size_t n = 0; n < N; ++n) {
      const Eigen::Vector2d x = d.camera(Eigen::Vector3d(s.pose.transform(d.object[n]))) + Eigen::Vector2d(g(rng), g(rng));
      d.means.insert(d.means.end(), {x(0), x(1)});
      d.covs.insert(d.covs.end(), {2.25, 0.2, 0.2, 2.25});
      d.x3d.insert(d.x3d.end(), {d.object[n](0), d.object[n](1), d.object[n](2)});
    }
    const Eigen::Matrix3d Km = d.camera.K();
    for (int k = 0; k < 9; ++k) d.K.push_back(Km(k / 3, k % 3));
  }
  return d;
}

using Result = cp_test::BatchBuffers;

Result run_predictions(const Estimator& est, const Data& d, unsigned threads) {
  Result r;
  const cp::PredictionBatch in{d.B, d.N, d.means.data(), d.covs.data()};
  cp::estimate_batch<cp::Tangent, cp::MahalanobisScore>(est, in, 3.0, cp::PoseRegionOptions{}, r.output(d.B, d.N),
                                                        cp::BatchOptions{threads});
  return r;
}

Result run_correspondences(const Data& d, unsigned threads) {
  Result r;
  cp::CorrespondenceBatch in;
  in.batch = d.B;
  in.keypoints = d.N;
  in.x2d = d.means.data();
  in.x3d = d.x3d.data();
  in.x3d_per_item = true;
  in.K = d.K.data();
  in.K_per_item = true;
  in.covs = d.covs.data();
  cp::estimate_correspondence_batch<cp::Tangent, cp::MahalanobisScore>(cp::HuberLoss(1.345), in, 3.0, cp::PoseRegionOptions{},
                                                                      r.output(d.B, d.N), cp::BatchOptions{threads});
  return r;
}

}  // namespace

TEST_CASE("batches on 1, 2 and 4 threads give the same bits", "[batch][threads]") {
  const Data d = make_data(24, 9, 7);
  const Estimator est(cp::PinholeObjective<cp::HuberLoss>(d.camera, d.object, cp::HuberLoss(1.345)),
                      cp::EpnpInitializer(d.camera, d.object));
  const Result p1 = run_predictions(est, d, 1), c1 = run_correspondences(d, 1);
  for (const auto& s : p1.status) REQUIRE(s == cp::PipelineStatus::Success);
  for (const auto& s : c1.status) REQUIRE(s == cp::PipelineStatus::Success);
  for (unsigned threads : {2u, 4u}) {
    INFO(threads << " threads");
    CHECK(run_predictions(est, d, threads) == p1);
    CHECK(run_correspondences(d, threads) == c1);
  }
}

TEST_CASE("the bindings' pattern: 4 threads call one estimator's batch and the correspondence batch at once",
          "[batch][threads]") {
  const Data d = make_data(16, 12, 11);
  const Estimator est(cp::PinholeObjective<cp::HuberLoss>(d.camera, d.object, cp::HuberLoss(1.345)),
                      cp::EpnpInitializer(d.camera, d.object));
  const Result p_ref = run_predictions(est, d, 1), c_ref = run_correspondences(d, 1);
  std::vector<Result> results(8);
  std::vector<std::thread> callers;
  for (std::size_t k = 0; k < 4; ++k) {
    // each caller runs a pool of its own (2 threads) on the shared, const estimator
    callers.emplace_back([&, k] {
      results[2 * k] = run_predictions(est, d, 2);
      results[2 * k + 1] = run_correspondences(d, 2);
    });
  }
  for (auto& c : callers) c.join();
  for (std::size_t k = 0; k < 4; ++k) {
    INFO("caller " << k);
    CHECK(results[2 * k] == p_ref);
    CHECK(results[2 * k + 1] == c_ref);
  }
}
