/// @file
/// The thread pool of the batch layers: for_each_item() runs one function per item on
/// std::threads, each with its own copy of a worker (an estimator), and returns the exceptions it
/// caught per item. pipeline/batch.hpp and pipeline/correspondence_batch.hpp run on it; so may a
/// user's own per-item work.
///
/// Read next: `pipeline/batch.hpp` (B instances of Gaussian keypoint predictions on this pool).
#pragma once

#include <algorithm>
#include <atomic>
#include <cstddef>
#include <exception>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

namespace conformal_pose {

/// How a batch is spread over threads. Results do not depend on either field.
struct BatchOptions {
  /// Worker threads; 0 = std::thread::hardware_concurrency(). Never more than the items; 1 runs on
  /// the calling thread with no thread started.
  unsigned threads = 0;
  /// Items a worker claims at a time from the shared counter (load balance against contention).
  std::size_t chunk = 4;
};

/// The threads a batch of `items` runs on for a request (0 = all cores).
/// @param requested BatchOptions::threads: 0 for std::thread::hardware_concurrency() (1 if unknown).
/// @param items the batch size B.
/// @return min(requested or the core count, items), and at least 1 (also for items = 0).
inline unsigned batch_threads(unsigned requested, std::size_t items) {
  unsigned t = requested;
  if (t == 0) t = std::max(1u, std::thread::hardware_concurrency());
  if (static_cast<std::size_t>(t) > items) t = static_cast<unsigned>(std::max<std::size_t>(items, 1));
  return t;
}

/// An exception caught for one item.
struct BatchError {
  std::size_t index = 0;  ///< item i, in [0, items)
  std::string message;    ///< the exception's what(), or "unknown exception" for a non-std one
};

/// Calls fn(worker, i) for every i in [0, items), on batch_threads(options.threads, items) threads,
/// each with its own copy of `prototype` (the calling thread is one of them). An exception from
/// fn(worker, i) is caught and returned for item i (sorted by index); the other items still run.
/// Items are claimed in chunks of options.chunk from a shared counter, so which worker runs item i
/// varies between runs: fn must not let a worker's state from earlier items change item i's result.
/// @tparam Worker copy-constructible per-thread state (e.g. an estimator).
/// @tparam Fn callable as fn(Worker&, std::size_t); its return value is ignored.
/// @param items number of items; 0 returns at once without copying the prototype.
/// @param prototype copied once per thread, on the calling thread, before any thread starts.
/// @param fn the per-item work; called concurrently from several threads on different workers.
/// @param options thread count and chunk size (chunk 0 counts as 1).
/// @return the caught exceptions, one per failed item, sorted by index (empty when none threw).
template <class Worker, class Fn>
std::vector<BatchError> for_each_item(std::size_t items, const Worker& prototype, Fn&& fn, const BatchOptions& options = {}) {
  std::vector<BatchError> errors;
  if (items == 0) return errors;
  const unsigned threads = batch_threads(options.threads, items);
  const std::size_t chunk = std::max<std::size_t>(options.chunk, 1);
  std::atomic<std::size_t> next{0};
  std::mutex error_mutex;
  auto run = [&](Worker& worker) {
    for (;;) {
      const std::size_t begin = next.fetch_add(chunk, std::memory_order_relaxed);
      if (begin >= items) return;
      const std::size_t end = std::min(items, begin + chunk);
      for (std::size_t i = begin; i < end; ++i) {
        try {
          fn(worker, i);
        } catch (const std::exception& e) {
          std::lock_guard<std::mutex> lock(error_mutex);
          errors.push_back({i, e.what()});
        } catch (...) {
          std::lock_guard<std::mutex> lock(error_mutex);
          errors.push_back({i, "unknown exception"});
        }
      }
    }
  };
  if (threads == 1) {
    Worker worker(prototype);
    run(worker);
  } else {
    // Copies are made on the calling thread, before any worker starts: the prototype is only read.
    std::vector<Worker> workers(static_cast<std::size_t>(threads), prototype);
    std::vector<std::thread> pool;
    pool.reserve(threads - 1);
    for (unsigned k = 1; k < threads; ++k) pool.emplace_back([&, k] { run(workers[k]); });
    run(workers[0]);
    for (auto& th : pool) th.join();
  }
  std::sort(errors.begin(), errors.end(), [](const BatchError& a, const BatchError& b) { return a.index < b.index; });
  return errors;
}

}  // namespace conformal_pose
