#pragma once

// The cell clock. Every driver timestamps with it and every wait in driver code goes through it,
// so that a simulated cell can run as fast as possible (tests, benchmarks) or in real time times
// a factor (the server) with the same code.

#include <functional>
#include <mutex>

#include "cellsrv/drivers/cell_time.h"

namespace cellsrv {

/// Threading: every method may be called from any thread.
class Clock {
 public:
  virtual ~Clock() = default;

  virtual CellTime now() const = 0;

  /// Blocks until `predicate()` is true (returns true) or now() >= deadline (returns false).
  /// `predicate` is evaluated on the calling thread, without any clock lock held, at least once
  /// per clock tick (one controller cycle for the simulated clock). It must not block.
  virtual bool WaitUntil(const std::function<bool()>& predicate, CellTime deadline) = 0;

  /// Blocks until now() >= t.
  void SleepUntil(CellTime t) {
    WaitUntil([] { return false; }, t);
  }
  void SleepFor(CellDuration d) { SleepUntil(now() + d); }
};

/// Wall time (std::chrono::steady_clock) since construction, for real hardware. WaitUntil polls
/// the predicate every `poll_period`.
class SteadyClock final : public Clock {
 public:
  explicit SteadyClock(CellDuration poll_period = std::chrono::milliseconds(4));

  CellTime now() const override;
  bool WaitUntil(const std::function<bool()>& predicate, CellTime deadline) override;

 private:
  std::chrono::steady_clock::time_point epoch_;
  CellDuration poll_period_;
};

}  // namespace cellsrv
