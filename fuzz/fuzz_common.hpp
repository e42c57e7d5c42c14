// Shared pieces of the core fuzz targets: decoding fuzz bytes into hostile doubles, and the checks.
#pragma once

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <string>

#include <fuzzer/FuzzedDataProvider.h>

#include <Eigen/Core>

namespace cp_fuzz {

/// Doubles biased towards the values that break numerical code: the first byte picks a special
/// value, a small integer, a "normal" value in a realistic range, or raw IEEE bits.
class Reader {
 public:
  Reader(const std::uint8_t* data, std::size_t size) : p_(data, size) {}

  bool empty() { return p_.remaining_bytes() == 0; }
  std::uint8_t byte() { return p_.ConsumeIntegral<std::uint8_t>(); }
  bool flag() { return byte() & 1; }
  template <class T>
  T integer(T lo, T hi) {
    return p_.ConsumeIntegralInRange<T>(lo, hi);
  }

  /// A double near `typical` (scaled by `spread`) most of the time, a hostile one otherwise.
  double real(double typical = 0.0, double spread = 1.0) {
    static const double kSpecial[] = {0.0,
                                      -0.0,
                                      1.0,
                                      -1.0,
                                      std::numeric_limits<double>::quiet_NaN(),
                                      std::numeric_limits<double>::infinity(),
                                      -std::numeric_limits<double>::infinity(),
                                      std::numeric_limits<double>::denorm_min(),
                                      std::numeric_limits<double>::min(),
                                      std::numeric_limits<double>::max(),
                                      -std::numeric_limits<double>::max(),
                                      std::numeric_limits<double>::epsilon(),
                                      1e300,
                                      -1e300,
                                      1e-300,
                                      1e150,
                                      1e-150,
                                      1e20,
                                      1e-20,
                                      0.5,
                                      1e-9,
                                      1.0 - 1e-16};
    const std::uint8_t sel = byte();
    if (sel < 40) return kSpecial[sel % (sizeof(kSpecial) / sizeof(kSpecial[0]))];
    if (sel < 60) return static_cast<double>(static_cast<int>(byte()) - 128);
    if (sel < 80) {
      std::uint64_t bits = p_.ConsumeIntegral<std::uint64_t>();
      double v;
      std::memcpy(&v, &bits, sizeof v);
      return v;
    }
    // Realistic: typical + spread * u, u in [-1, 1] with 16 bits.
    const double u = static_cast<double>(p_.ConsumeIntegral<std::uint16_t>()) / 32767.5 - 1.0;
    return typical + spread * u;
  }
  /// Same as real() but the "realistic" branch stays in (lo, hi).
  double real_in(double lo, double hi) { return real(0.5 * (lo + hi), 0.5 * (hi - lo)); }

 private:
  FuzzedDataProvider p_;
};

[[noreturn]] inline void fail(const std::string& what) {
  std::fprintf(stderr, "\n*** fuzz check failed: %s\n", what.c_str());
  std::abort();
}

template <class Derived>
void require_finite(const Eigen::MatrixBase<Derived>& m, const char* what) {
  for (Eigen::Index j = 0; j < m.cols(); ++j)
    for (Eigen::Index i = 0; i < m.rows(); ++i)
      if (!std::isfinite(static_cast<double>(m(i, j)))) fail(std::string(what) + ": a non-finite entry in a success result");
}
inline void require_finite(double v, const char* what) {
  if (!std::isfinite(v)) fail(std::string(what) + ": non-finite value in a success result");
}
inline void require(bool ok, const std::string& what) {
  if (!ok) fail(what);
}

inline void require_rotation(const Eigen::Matrix3d& R, const char* what) {
  require_finite(R, what);
  const double orth = (R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff();
  if (!(orth < 1e-6) || !(R.determinant() > 0.0)) fail(std::string(what) + ": not a rotation matrix");
}

}  // namespace cp_fuzz
