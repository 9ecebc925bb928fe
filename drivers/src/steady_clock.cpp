#include <algorithm>
#include <thread>

#include "cellsrv/drivers/clock.h"

namespace cellsrv {

SteadyClock::SteadyClock(CellDuration poll_period)
    : epoch_(std::chrono::steady_clock::now()), poll_period_(poll_period) {}

CellTime SteadyClock::now() const {
  return CellTime(
      std::chrono::duration_cast<CellDuration>(std::chrono::steady_clock::now() - epoch_));
}

bool SteadyClock::WaitUntil(const std::function<bool()>& predicate, CellTime deadline) {
  while (true) {
    if (predicate()) return true;
    const CellTime t = now();
    if (t >= deadline) return false;
    const CellDuration sleep = std::min<CellDuration>(poll_period_, deadline - t);
    std::this_thread::sleep_for(sleep);
  }
}

}  // namespace cellsrv
