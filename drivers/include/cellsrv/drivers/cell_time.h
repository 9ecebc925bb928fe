#pragma once

// Time on the one cell clock. Every timestamp the drivers produce (robot states, latched poses,
// later scanner profiles and camera frames) is a `CellTime`, so that data from different devices
// can be matched by time without conversions.

#include <chrono>
#include <cstdint>

namespace cellsrv {

/// Tag type that makes cell time a distinct std::chrono clock: a `CellTime` cannot be mixed up
/// with a wall-clock `std::chrono::system_clock::time_point` by accident. Which `Clock`
/// implementation advances it (simulated or steady wall time) is the cell's choice.
struct CellClockTag {
  using rep = std::int64_t;
  using period = std::nano;
  using duration = std::chrono::nanoseconds;
  using time_point = std::chrono::time_point<CellClockTag, duration>;
  static constexpr bool is_steady = true;
};

/// Integer nanoseconds, so that adding 4 ms cycles is exact and simulations are reproducible.
using CellDuration = std::chrono::nanoseconds;
/// Nanoseconds since the cell clock's epoch (the start of the simulation or of the server).
using CellTime = CellClockTag::time_point;

/// Seconds as a double, for arithmetic in SI units.
inline double ToSeconds(CellDuration d) { return std::chrono::duration<double>(d).count(); }
inline double ToSeconds(CellTime t) { return ToSeconds(t.time_since_epoch()); }

/// Rounds to the nearest nanosecond.
inline CellDuration SecondsToDuration(double seconds) {
  return std::chrono::round<CellDuration>(std::chrono::duration<double>(seconds));
}

}  // namespace cellsrv
