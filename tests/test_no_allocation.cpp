// No heap allocation on the fixed-size hot paths. Two counters, each with a positive control:
//  - every replaceable global operator new (plain, array, nothrow, aligned) is replaced in this
//    executable by a counting version;
//  - Eigen allocates through std::malloc, not operator new, so EIGEN_RUNTIME_NO_MALLOC plus an
//    eigen_assert hook counts Eigen's heap allocations while they are forbidden.
// Under AddressSanitizer the replacement still links and counts (ASan then only loses its
// new/delete mismatch check); the positive controls below would fail if it did not.

// Must precede every Eigen include (test_util.hpp and the library headers include Eigen).
#define EIGEN_RUNTIME_NO_MALLOC
#include <cstdio>
#include <cstdlib>
#include <cstring>
namespace cp_alloc {
inline long eigen_mallocs = 0;
[[noreturn]] inline void eigen_assert_abort(const char* expr) {
  std::fprintf(stderr, "Eigen assertion failed: %s\n", expr);
  std::abort();
}
inline void eigen_assert_failed(const char* expr) {
  if (std::strstr(expr, "heap allocation is forbidden") != nullptr) {
    ++eigen_mallocs;
    return;
  }
  eigen_assert_abort(expr);
}
}  // namespace cp_alloc
#define eigen_assert(x) ((x) ? (void)0 : ::cp_alloc::eigen_assert_failed(#x))

#include <atomic>
#include <cstddef>
#include <new>
#include <random>
#include <set>
#include <vector>

#include "test_util.hpp"

#include "conformal_pose/calibration/keypoint_calibrator.hpp"
#include "conformal_pose/ift/ift.hpp"
#include "conformal_pose/pipeline/deterministic_region.hpp"
#include "conformal_pose/pnp/epnp.hpp"
#include "conformal_pose/pnp/refine.hpp"
#include "conformal_pose/propagation/pose_covariance.hpp"

namespace {
std::atomic<long> g_news{0};

void* counted_alloc(std::size_t size) {
  ++g_news;
  if (void* p = std::malloc(size ? size : 1)) return p;
  throw std::bad_alloc();
}
void* counted_alloc_aligned(std::size_t size, std::align_val_t al) {
  ++g_news;
  const std::size_t a = static_cast<std::size_t>(al) < sizeof(void*) ? sizeof(void*) : static_cast<std::size_t>(al);
  void* p = nullptr;
  if (posix_memalign(&p, a, size ? size : 1) != 0) throw std::bad_alloc();
  return p;
}
}  // namespace

void* operator new(std::size_t n) { return counted_alloc(n); }
void* operator new[](std::size_t n) { return counted_alloc(n); }
void* operator new(std::size_t n, const std::nothrow_t&) noexcept {
  try {
    return counted_alloc(n);
  } catch (...) {
    return nullptr;
  }
}
void* operator new[](std::size_t n, const std::nothrow_t&) noexcept {
  try {
    return counted_alloc(n);
  } catch (...) {
    return nullptr;
  }
}
void* operator new(std::size_t n, std::align_val_t a) { return counted_alloc_aligned(n, a); }
void* operator new[](std::size_t n, std::align_val_t a) { return counted_alloc_aligned(n, a); }
void* operator new(std::size_t n, std::align_val_t a, const std::nothrow_t&) noexcept {
  try {
    return counted_alloc_aligned(n, a);
  } catch (...) {
    return nullptr;
  }
}
void* operator new[](std::size_t n, std::align_val_t a, const std::nothrow_t&) noexcept {
  try {
    return counted_alloc_aligned(n, a);
  } catch (...) {
    return nullptr;
  }
}
void operator delete(void* p) noexcept { std::free(p); }
void operator delete[](void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t) noexcept { std::free(p); }
void operator delete(void* p, const std::nothrow_t&) noexcept { std::free(p); }
void operator delete[](void* p, const std::nothrow_t&) noexcept { std::free(p); }
void operator delete(void* p, std::align_val_t) noexcept { std::free(p); }
void operator delete[](void* p, std::align_val_t) noexcept { std::free(p); }
void operator delete(void* p, std::size_t, std::align_val_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t, std::align_val_t) noexcept { std::free(p); }
void operator delete(void* p, std::align_val_t, const std::nothrow_t&) noexcept { std::free(p); }
void operator delete[](void* p, std::align_val_t, const std::nothrow_t&) noexcept { std::free(p); }

namespace cp = conformal_pose;

namespace {

/// Heap allocations (operator new, and Eigen's while forbidden) made by f().
struct Allocations {
  long news = 0;
  long eigen = 0;
};
template <class F>
Allocations count_allocations(F&& f) {
  const long n0 = g_news.load();
  const long e0 = cp_alloc::eigen_mallocs;
  Eigen::internal::set_is_malloc_allowed(false);
  f();
  Eigen::internal::set_is_malloc_allowed(true);
  return {g_news.load() - n0, cp_alloc::eigen_mallocs - e0};
}

struct NoisyScene {
  cp::PinholeCamera<double> cam = cp_test::linemod_camera();
  cp_test::Scene scene;
  std::vector<cp::PinholeReprojectionTerm<cp::HuberLoss>> terms;
  std::vector<Eigen::Vector2d> x;
  std::vector<double> weights;
  cp::KeypointPrediction<double> predictions;
  cp::KeypointRegions<double> regions;
};

NoisyScene make_scene(std::mt19937_64& rng, int N) {
  NoisyScene s;
  s.scene = cp_test::random_scene(rng, N, s.cam);
  std::normal_distribution<double> n01(0.0, 1.0);
  const Eigen::Matrix2d cov = (Eigen::Matrix2d() << 4.0, 0.5, 0.5, 2.0).finished();
  for (int n = 0; n < N; ++n) {
    cp::PinholeReprojectionTerm<cp::HuberLoss> t;
    t.z = s.scene.points_obj[static_cast<std::size_t>(n)];
    t.W = cov.inverse();
    t.camera = s.cam;
    s.terms.push_back(t);
    s.x.push_back(s.scene.keypoints[static_cast<std::size_t>(n)] + 1.5 * Eigen::Vector2d(n01(rng), n01(rng)));
    s.weights.push_back(0.7);
    s.predictions.emplace_back(s.x.back(), cov);
  }
  s.regions = cp::KeypointCalibrator<cp::MahalanobisScore>::regions(s.predictions, 3.0);
  return s;
}

}  // namespace

TEST_CASE("the allocation counters count (positive controls)", "[allocation]") {
  // No Catch assertion inside the counted lambdas: Catch may allocate while reporting.
  std::size_t size = 0;
  const Allocations a = count_allocations([&] {
    std::vector<int> v;
    v.push_back(1);
    size = v.size();
  });
  CHECK(size == 1);
  CHECK(a.news >= 1);
  double sum = 0.0;
  const Allocations e = count_allocations([&] {
    Eigen::VectorXd v(16);
    v.setOnes();
    sum = v.sum();
  });
  CHECK(sum == 16.0);
  CHECK(e.eigen >= 1);
  CHECK(e.news == 0);  // Eigen's allocation goes through malloc: only the Eigen hook sees it
  double first = 0.0;
  const Allocations aligned = count_allocations([&] {
    struct alignas(64) Big {
      double d[8];
    };
    auto* p = new Big();
    p->d[0] = 1.0;
    first = p->d[0];
    delete p;
  });
  CHECK(first == 1.0);
  CHECK(aligned.news == 1);
}

TEST_CASE("fixed-size hot paths do not allocate", "[allocation]") {
  auto rng = cp_test::rng_for_test();
  for (int N : {4, 9, 64}) {
    CAPTURE(N);
    const NoisyScene s = make_scene(rng, N);
    const std::size_t n = s.terms.size();

    cp::EpnpResult<double> e;
    const Allocations ae = count_allocations(
        [&] { e = cp::epnp(s.cam, s.scene.points_obj.data(), s.x.data(), n, s.weights.data()); });
    REQUIRE(e.ok());
    CHECK(ae.news == 0);
    CHECK(ae.eigen == 0);

    cp::RefineResult<double> r;
    const Allocations ar = count_allocations([&] { r = cp::refine_pose(s.terms.data(), s.x.data(), n, e.pose); });
    REQUIRE(r.ok());
    CHECK(ar.news == 0);
    CHECK(ar.eigen == 0);

    cp::IftResult out;
    cp::ift_jacobian_fast(s.terms.data(), s.x.data(), n, r.pose, out);  // warm-up: sizes J
    REQUIRE(out.ok());
    for (cp::HessianKind mode : {cp::HessianKind::Exact, cp::HessianKind::GaussNewton}) {
      const Allocations ai = count_allocations([&] { cp::ift_jacobian_fast(s.terms.data(), s.x.data(), n, r.pose, out, {}, mode); });
      REQUIRE(out.ok());
      CHECK(ai.news == 0);
      CHECK(ai.eigen == 0);
    }
    // The generic nested fixed-size autodiff path, into the same (sized) result.
    const Allocations ag = count_allocations([&] { cp::ift_jacobian(s.terms.data(), s.x.data(), n, r.pose, out); });
    REQUIRE(out.ok());
    CHECK(ag.news == 0);
    CHECK(ag.eigen == 0);

    cp::Matrix6d Sigma;
    double volume = 0.0;
    const Allocations ap = count_allocations([&] {
      Sigma = cp::propagate_covariance(out.J_pose_keypoints, s.regions);
      cp::Ellipsoid3 el;
      el.shape = Sigma.topLeftCorner<3, 3>();
      volume = el.volume() + (el.contains_offset(Eigen::Vector3d::Zero()) ? 1.0 : 0.0);
    });
    CHECK(volume > 1.0);
    CHECK(ap.news == 0);
    CHECK(ap.eigen == 0);
  }
}

TEST_CASE("the pipeline's estimate() does not allocate after a warm-up call", "[allocation]") {
  auto rng = cp_test::rng_for_test();
  for (int N : {4, 9, 64}) {
    CAPTURE(N);
    const NoisyScene s = make_scene(rng, N);
    cp::DeterministicPoseRegion<cp::EulerZYX, cp::HuberLoss> est(s.cam, s.scene.points_obj);
    REQUIRE(est.estimate(s.predictions, s.regions).ok());  // warm-up
    for (int rep = 0; rep < 2; ++rep) {
      bool ok = false;
      const Allocations a = count_allocations([&] { ok = est.estimate(s.predictions, s.regions).ok(); });
      REQUIRE(ok);
      CHECK(a.news == 0);
      // make_pose_region propagates in the chart first (A Sigma_local A^T), so no 6 x 2N temporary.
      CHECK(a.eigen == 0);
    }
  }
}

TEST_CASE("the pipeline's estimate() does not allocate on new images after one warm-up call", "[allocation]") {
  // New noise each image, so the LM's step count (and which of its two linearizations ends with
  // H_yx) changes from call to call; only the warm-up may size its arrays.
  auto rng = cp_test::rng_for_test();
  std::normal_distribution<double> n01(0.0, 1.0);
  for (int N : {9, 64, 300}) {
    CAPTURE(N);
    const NoisyScene s = make_scene(rng, N);
    cp::DeterministicPoseRegion<cp::EulerZYX, cp::HuberLoss> est(s.cam, s.scene.points_obj);
    REQUIRE(est.estimate(s.predictions, s.regions).ok());  // warm-up
    std::set<int> steps;
    for (int image = 0; image < 12; ++image) {
      CAPTURE(image);
      cp::KeypointPrediction<double> predictions;
      const double px = 0.25 + 0.25 * image;
      for (int n = 0; n < N; ++n)
        predictions.emplace_back(s.scene.keypoints[static_cast<std::size_t>(n)] + px * Eigen::Vector2d(n01(rng), n01(rng)),
                                 s.predictions[static_cast<std::size_t>(n)].cov());
      const auto regions = cp::KeypointCalibrator<cp::MahalanobisScore>::regions(predictions, 3.0);
      bool ok = false;
      int iterations = 0;
      const Allocations a = count_allocations([&] {
        const auto& r = est.estimate(predictions, regions);
        ok = r.ok();
        iterations = r.refine.iterations;
      });
      REQUIRE(ok);
      steps.insert(iterations);
      CHECK(a.news == 0);
      CHECK(a.eigen == 0);
    }
    CHECK(steps.size() >= 2);  // both parities of the LM's pointer swaps, or at least two step counts
  }
}
