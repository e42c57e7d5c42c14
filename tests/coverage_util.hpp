// Coverage checks shared by the simulation tests: an observed coverage against the split-conformal
// band [1 - eps, 1 - eps + 1/(m+1)).
#pragma once

#include <cstddef>

#include <catch2/catch.hpp>

#include "conformal_pose/metrics/metrics.hpp"

namespace cp_test {

/// The observed coverage is consistent with the conformal band [1 - eps, 1 - eps + 1/(m+1)): its
/// Clopper-Pearson interval at confidence 1 - 1e-4 meets the band.
inline void check_in_band(std::size_t covered, std::size_t reps, double eps, std::size_t m, const char* what) {
  const conformal_pose::BinomialInterval ci = conformal_pose::binomial_interval(covered, reps, 1.0 - 1e-4);
  const double lo = 1.0 - eps, hi = 1.0 - eps + 1.0 / double(m + 1);
  INFO(what << ": eps " << eps << ", m " << m << ", coverage " << double(covered) / double(reps) << ", CP ["
            << ci.lower << ", " << ci.upper << "], band [" << lo << ", " << hi << ")");
  CHECK(ci.upper >= lo);
  CHECK(ci.lower < hi);
}

}  // namespace cp_test
