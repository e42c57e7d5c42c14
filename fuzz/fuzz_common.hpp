// Shared pieces of the core fuzz targets: decoding fuzz bytes into hostile doubles, and the checks.
#pragma once

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <sstream>
#include <string>

#include <fuzzer/FuzzedDataProvider.h>

#include <Eigen/Core>

namespace cp_fuzz {

/// A double with all 17 significant digits, for failure messages.
inline std::string num(double v) {
  std::ostringstream os;
  os.precision(17);
  os << v;
  return os.str();
}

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

/// The conformal ranks a correct implementation may return, computed independently of
/// conformal_rank: exact binary arithmetic on eps's bits (eps = M 2^-F, M < 2^53), no floating
/// point. Exact rule: the smallest k with k >= (n+1)(1-eps), i.e. (n+1) - floor((n+1) eps);
/// Paper rule: n - floor(n eps) + 1, or n + 1 when floor(n eps) = 0. The library reads eps as the
/// decimal it was written as ((1 - 0.9) * 10 must count as 1), so a product within `snap` of an
/// integer may also be rounded to it: then the one other rank is accepted too, and nothing else.
struct RankSet {
  bool known = false;  ///< false: outside the oracle's range (n + 1 >= 2^32), nothing checked
  std::uint64_t first = 0, second = 0;
  bool contains(std::uint64_t k) const { return !known || k == first || k == second; }
};

inline RankSet conformal_rank_oracle(std::uint64_t n, double eps, bool exact_rule) {
  RankSet r;
  if (!(eps > 0.0 && eps < 1.0) || n == 0 || n + 1 >= (std::uint64_t(1) << 32)) return r;
  int e = 0;
  const double f = std::frexp(eps, &e);  // eps = f 2^e, f in [0.5, 1), e <= 0
  const auto M = static_cast<std::uint64_t>(std::ldexp(f, 53));
  const int F = 53 - e;  // eps = M 2^-F exactly
  const std::uint64_t c = exact_rule ? n + 1 : n;  // the product is c eps
  // floor(c eps) and the distance of c eps above it (frac) and below the next integer (1 - frac).
  std::uint64_t fl = 0;
  long double frac = 0.0L;
  using u128 = unsigned __int128;
  const u128 prod = static_cast<u128>(c) * M;  // < 2^85
  if (F <= 120) {
    fl = static_cast<std::uint64_t>(prod >> F);
    const u128 rem = prod & ((static_cast<u128>(1) << F) - 1);
    frac = std::ldexp(static_cast<long double>(rem), -F);
  } else {
    frac = std::ldexp(static_cast<long double>(prod), -F);  // c eps < 2^-35: floor 0
  }
  const long double snap = 1.1e-9L + 16.0L * std::numeric_limits<double>::epsilon() * static_cast<long double>(c);
  r.known = true;
  if (exact_rule) {
    // k = ceil((n+1) - c eps) = c - fl; snapped when c eps sits just below fl + 1 (k one lower).
    r.first = c - fl;
    r.second = (1.0L - frac <= snap && frac > 0.0L) ? c - fl - 1 : r.first;
    if (r.second < 1) r.second = 1;  // the rank is at least 1
    if (r.first < 1) r.first = 1;
  } else {
    // m = floor(n eps); snapped up when n eps sits just below the next integer.
    const std::uint64_t m1 = fl, m2 = (1.0L - frac <= snap && frac > 0.0L) ? fl + 1 : fl;
    r.first = m1 == 0 ? n + 1 : n - m1 + 1;
    r.second = m2 == 0 ? n + 1 : n - m2 + 1;
  }
  return r;
}

/// Count-based check that q is the k-th smallest of the scores, without sorting: q is one of the
/// scores, at least k scores are <= q, and fewer than k are < q.
template <class Container>
bool is_kth_smallest(const Container& scores, double q, std::uint64_t k) {
  std::uint64_t le = 0, lt = 0;
  bool present = false;
  for (const double s : scores) {
    le += s <= q ? 1 : 0;
    lt += s < q ? 1 : 0;
    present = present || s == q;
  }
  return present && le >= k && lt < k;
}

}  // namespace cp_fuzz
