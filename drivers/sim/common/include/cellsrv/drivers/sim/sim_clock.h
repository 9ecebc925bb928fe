#pragma once

// The simulated cell clock. Simulated time advances in whole controller cycles (4 ms); each
// cycle the clock steps every registered SimDevice (in the mock cell: the arm, then the scanner) in
// registration order, then publishes the new time.
//
// Two modes:
// - Stepped (the default; tests, benchmarks): no thread. Time advances only when someone calls
//   StepCycles() or waits on the clock (WaitUntil, SleepUntil, and through them
//   Robot::WaitMotionDone / ReadStoppedPose): the waiting thread itself steps the simulation,
//   as fast as the CPU allows, until its condition holds. With a single client thread this is
//   fully deterministic: commands land on exactly the cycle at which they are issued.
// - Real time (the server): StartRealTime(factor) starts one stepping thread that paces cycles to
//   wall time times `factor` (factor = infinity: free-running, no pacing). Waiters block on a
//   condition variable that every cycle notifies. StopRealTime() joins the thread and returns
//   to stepped mode.
//
// Threading: all methods may be called from any thread. Stepping is serialised (one cycle at a
// time). Devices must be added before they can be stepped concurrently (i.e. before
// StartRealTime or any concurrent waits) and must outlive their registration; RemoveDevice() is
// for orderly teardown in stepped mode.

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <mutex>
#include <thread>
#include <vector>

#include "cellsrv/drivers/clock.h"

namespace cellsrv::sim {

/// A simulated device stepped by the SimClock.
class SimDevice {
 public:
  virtual ~SimDevice() = default;
  /// Advances the device to time `now` (one controller cycle after the previous call). Called
  /// by whichever thread steps the clock, never concurrently with itself.
  virtual void Step(CellTime now) = 0;
};

class SimClock final : public Clock {
 public:
  static constexpr CellDuration kCycle = std::chrono::milliseconds(4);

  SimClock() = default;
  /// Stops the real-time thread if it runs.
  ~SimClock() override;
  SimClock(const SimClock&) = delete;
  SimClock& operator=(const SimClock&) = delete;

  void AddDevice(SimDevice& device);
  void RemoveDevice(SimDevice& device);

  CellTime now() const override { return CellTime(CellDuration(now_ns_.load())); }
  /// Number of cycles stepped so far (now() == cycles() * kCycle).
  std::uint64_t cycles() const { return cycles_.load(); }

  bool WaitUntil(const std::function<bool()>& predicate, CellTime deadline) override;

  /// Steps `n` cycles on the calling thread. Throws DriverError(kInvalidTransition) in real-time
  /// mode (the thread owns time there).
  void StepCycles(std::int64_t n);

  /// Starts the stepping thread at `factor` times wall time (> 0; infinity for free-running).
  /// Throws DriverError(kInvalidArgument) for factor <= 0, kInvalidTransition if already running.
  void StartRealTime(double factor);
  /// Stops the stepping thread (no-op in stepped mode).
  void StopRealTime();
  bool real_time() const;
  double real_time_factor() const;

 private:
  void StepOnce();
  void Run(double factor);

  std::mutex step_mutex_;  // serialises StepOnce; guards devices_
  std::vector<SimDevice*> devices_;

  std::atomic<std::int64_t> now_ns_{0};
  std::atomic<std::uint64_t> cycles_{0};

  mutable std::mutex mutex_;  // guards the fields below; cv_ signals each cycle and mode changes
  std::condition_variable cv_;
  bool real_time_ = false;
  bool stop_requested_ = false;
  double factor_ = 0.0;
  std::thread thread_;
};

}  // namespace cellsrv::sim
