/// @file
/// Portable random primitives: the same numbers from std::mt19937_64 on every standard library
/// (std::uniform_real_distribution and friends are implementation-defined).
///
/// Read next: `baselines/ransag.hpp` (the RANSAG baseline's sampler draws from these).
#pragma once

#include <cstdint>

namespace conformal_pose {

/// [0, 1) on the 2^-53 grid from 64 random bits (the top 53).
/// @param bits one draw of a 64-bit generator, e.g. std::mt19937_64()().
/// @return (bits >> 11) * 2^-53, in [0, 1 - 2^-53]; never 1.
inline double uniform01_from_bits(std::uint64_t bits) { return static_cast<double>(bits >> 11) * 0x1.0p-53; }

}  // namespace conformal_pose
