#include "cellsrv/drivers/sim/sim_clock.h"

#include <algorithm>
#include <cmath>
#include <string>

#include "cellsrv/drivers/errors.h"

namespace cellsrv::sim {

SimClock::~SimClock() { StopRealTime(); }

void SimClock::AddDevice(SimDevice& device) {
  std::lock_guard lock(step_mutex_);
  devices_.push_back(&device);
}

void SimClock::RemoveDevice(SimDevice& device) {
  std::lock_guard lock(step_mutex_);
  devices_.erase(std::remove(devices_.begin(), devices_.end(), &device), devices_.end());
}

void SimClock::StepOnce() {
  {
    std::lock_guard step_lock(step_mutex_);
    // Devices compute the state for the new time first; only then does now() move, so a thread
    // that sees now() == t also sees every device's state for t.
    const CellTime t = now() + kCycle;
    for (SimDevice* device : devices_) device->Step(t);
    now_ns_.store(t.time_since_epoch().count());
    cycles_.fetch_add(1);
  }
  {
    // Taking mutex_ orders this notification after a waiter's check of cycles_.
    std::lock_guard lock(mutex_);
  }
  cv_.notify_all();
}

bool SimClock::WaitUntil(const std::function<bool()>& predicate, CellTime deadline) {
  while (true) {
    if (predicate()) return true;
    if (now() >= deadline) return false;
    std::unique_lock lock(mutex_);
    if (!real_time_) {
      lock.unlock();
      StepOnce();
      continue;
    }
    const std::uint64_t seen = cycles_.load();
    cv_.wait(lock, [&] { return cycles_.load() != seen || !real_time_; });
  }
}

void SimClock::StepCycles(std::int64_t n) {
  {
    std::lock_guard lock(mutex_);
    if (real_time_) {
      throw DriverError(DriverErrorReason::kInvalidTransition,
                        "SimClock::StepCycles: the clock runs in real time; StopRealTime() first");
    }
  }
  for (std::int64_t i = 0; i < n; ++i) StepOnce();
}

void SimClock::StartRealTime(double factor) {
  if (!(factor > 0.0)) {
    throw DriverError(DriverErrorReason::kInvalidArgument,
                      "SimClock::StartRealTime: factor must be > 0, got " + std::to_string(factor));
  }
  std::lock_guard lock(mutex_);
  if (real_time_) {
    throw DriverError(DriverErrorReason::kInvalidTransition,
                      "SimClock::StartRealTime: already running");
  }
  real_time_ = true;
  stop_requested_ = false;
  factor_ = factor;
  thread_ = std::thread([this, factor] { Run(factor); });
}

void SimClock::StopRealTime() {
  std::thread thread;
  {
    std::lock_guard lock(mutex_);
    if (!real_time_) return;
    stop_requested_ = true;
    thread = std::move(thread_);
  }
  cv_.notify_all();
  thread.join();
  {
    std::lock_guard lock(mutex_);
    real_time_ = false;
    factor_ = 0.0;
  }
  cv_.notify_all();  // waiters go back to stepping themselves
}

bool SimClock::real_time() const {
  std::lock_guard lock(mutex_);
  return real_time_;
}

double SimClock::real_time_factor() const {
  std::lock_guard lock(mutex_);
  return factor_;
}

void SimClock::Run(double factor) {
  const auto start = std::chrono::steady_clock::now();
  const double cycle_wall_s = ToSeconds(kCycle) / factor;  // 0 when free-running
  for (std::uint64_t k = 1;; ++k) {
    {
      std::unique_lock lock(mutex_);
      if (std::isfinite(factor)) {
        // Pace cycle k to its wall time; a late cycle runs at once, so simulated time catches up
        // instead of drifting.
        const auto due = start + std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                                     std::chrono::duration<double>(cycle_wall_s * k));
        cv_.wait_until(lock, due, [&] { return stop_requested_; });
      }
      if (stop_requested_) return;
    }
    StepOnce();
  }
}

}  // namespace cellsrv::sim
