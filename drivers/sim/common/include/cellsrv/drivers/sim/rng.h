#pragma once

// The seeded random source of the mock cell. Every random process owns one, seeded explicitly,
// and there is no global generator, so that one seed fixes the whole simulation. Uniform and
// normal draws are computed here rather than with std::uniform_real_distribution /
// std::normal_distribution, whose outputs differ between standard libraries, so a seed gives
// the same simulation everywhere. NormalQuantile turns one uniform into a normal, for
// counter-based generators (the laser scanner's per-column noise).
//
// Threading: not thread-safe; each owner serialises its own draws.

#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <random>
#include <string_view>

#include "cellsrv/drivers/units.h"

namespace cellsrv::sim {

class Rng {
 public:
  explicit Rng(std::uint64_t seed) : engine_(seed) {}

  /// Seed of an independent stream named `stream` derived from a cell seed (splitmix64 of the
  /// seed and an FNV-1a hash of the name), so that adding a random process does not shift the
  /// draws of the others.
  static std::uint64_t DeriveSeed(std::uint64_t seed, std::string_view stream) {
    std::uint64_t h = 1469598103934665603ull;
    for (const char c : stream) {
      h ^= static_cast<unsigned char>(c);
      h *= 1099511628211ull;
    }
    std::uint64_t z = seed ^ h;
    z += 0x9E3779B97F4A7C15ull;
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
  }

  /// Uniform in [0, 1) with 53 random bits.
  double Uniform() { return static_cast<double>(engine_() >> 11) * 0x1.0p-53; }
  double Uniform(double lo, double hi) { return lo + (hi - lo) * Uniform(); }

  /// Standard normal (Box-Muller; the second value of each pair is kept for the next call).
  double Normal() {
    if (has_spare_) {
      has_spare_ = false;
      return spare_;
    }
    double u1 = Uniform();
    while (u1 <= 0.0) u1 = Uniform();
    const double u2 = Uniform();
    const double r = std::sqrt(-2.0 * std::log(u1));
    const double phi = 2.0 * kPi * u2;
    spare_ = r * std::sin(phi);
    has_spare_ = true;
    return r * std::cos(phi);
  }
  double Normal(double sigma) { return sigma * Normal(); }

 private:
  std::mt19937_64 engine_;  // its output sequence is fixed by the standard
  bool has_spare_ = false;
  double spare_ = 0.0;
};

namespace internal {
// A degree-7 polynomial, coefficients from the highest power down, by Estrin's scheme: three
// dependent multiply-adds deep instead of Horner's seven.
constexpr double Polynomial(const std::array<double, 8>& c, double x) {
  const double x2 = x * x;
  const double x4 = x2 * x2;
  return ((c[0] * x + c[1]) * x2 + (c[2] * x + c[3])) * x4 +
         ((c[4] * x + c[5]) * x2 + (c[6] * x + c[7]));
}
}  // namespace internal

/// The standard normal quantile (inverse CDF) of p in (0, 1): Wichura's algorithm AS 241
/// (PPND16, Applied Statistics 37, 1988; relative accuracy about 1e-16). A normal draw from one
/// uniform, for counter-based generators that must not depend on a pair; for |p - 0.5| <= 0.425
/// (85% of uniform draws) it needs no log, sqrt or trigonometry. Not for p outside (0, 1).
inline double NormalQuantile(double p) {
  static constexpr std::array<double, 8> kCentralNum = {
      2509.0809287301226727, 33430.575583588128105, 67265.770927008700853, 45921.953931549871457,
      13731.693765509461125, 1971.5909503065514427, 133.14166789178437745, 3.387132872796366608};
  static constexpr std::array<double, 8> kCentralDen = {
      5226.495278852545925,  28729.085735721942674, 39307.89580009271061,  21213.794301586595867,
      5394.1960214247511077, 687.1870074920579083,  42.313330701600911252, 1.0};
  static constexpr std::array<double, 8> kNearNum = {
      7.7454501427834140764e-4, 0.0227238449892691845833, 0.24178072517745061177,
      1.27045825245236838258,   3.64784832476320460504,   5.7694972214606914055,
      4.6303378461565452959,    1.42343711074968357734};
  static constexpr std::array<double, 8> kNearDen = {
      1.05075007164441684324e-9, 5.475938084995344946e-4,
      0.0151986665636164571966,  0.14810397642748007459,
      0.68976733498510000455,    1.6763848301838038494,
      2.05319162663775882187,    1.0};
  static constexpr std::array<double, 8> kFarNum = {
      2.01033439929228813265e-7, 2.71155556874348757815e-5, 0.0012426609473880784386,
      0.026532189526576123093,   0.29656057182850489123,    1.7848265399172913358,
      5.4637849111641143699,     6.6579046435011037772};
  static constexpr std::array<double, 8> kFarDen = {
      2.04426310338993978564e-15, 1.4215117583164458887e-7,
      1.8463183175100546818e-5,   7.868691311456132591e-4,
      0.0148753612908506148525,   0.13692988092273580531,
      0.59983220655588793769,     1.0};
  const double q = p - 0.5;
  if (std::abs(q) <= 0.425) {
    const double r = 0.180625 - q * q;
    return q * internal::Polynomial(kCentralNum, r) / internal::Polynomial(kCentralDen, r);
  }
  const double r = std::sqrt(-std::log(q < 0.0 ? p : 1.0 - p));
  const double x =
      r <= 5.0 ? internal::Polynomial(kNearNum, r - 1.6) / internal::Polynomial(kNearDen, r - 1.6)
               : internal::Polynomial(kFarNum, r - 5.0) / internal::Polynomial(kFarDen, r - 5.0);
  return q < 0.0 ? -x : x;
}

}  // namespace cellsrv::sim
