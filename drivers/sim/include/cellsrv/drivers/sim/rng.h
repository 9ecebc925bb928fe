#pragma once

// The seeded random source of the mock cell. Every random process owns one, seeded explicitly
// (DESIGN.md: no global generator). Uniform and normal draws are computed here rather than with
// std::uniform_real_distribution / std::normal_distribution, whose outputs differ between
// standard libraries, so a seed gives the same simulation everywhere.
//
// Threading: not thread-safe; each owner serialises its own draws.

#include <cmath>
#include <cstdint>
#include <random>
#include <string_view>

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
    const double phi = 2.0 * 3.14159265358979323846 * u2;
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

}  // namespace cellsrv::sim
