#pragma once

// The laser profile (line) scanner: profile vocabulary and the driver interface.
//
// Frames and units: millimetres, radians, times on the one cell clock (CellTime). A profile is a
// list of points (y, z) in the `laser` frame: the laser plane is the laser's YZ plane (x = 0),
// +z points away from the sensor, x is the sweep direction. Points are ordered by y (the sensor's
// columns), so neighbours in the vector are neighbours on the surface.
//
// Lifecycle (drivers/driver.h): profiles are produced only while ACTIVE. INACTIVE: `info()` and
// the buffered profiles can be read, triggering is refused (kNotActive). A device error (cable
// pulled, head fault) moves the scanner to FAULT; free-running stops and no trigger pulses are
// emitted until Reset() and Activate().

#include <cstdint>
#include <functional>
#include <vector>

#include <Eigen/Core>

#include "cellsrv/drivers/cell_time.h"
#include "cellsrv/drivers/driver.h"

namespace cellsrv {

/// One exposure of the line scanner.
struct Profile {
  /// Trigger sequence number: 1 for the first trigger after the driver was created, +1 per
  /// trigger (software snapshot or free-running pulse), never reused. The robot's position latch
  /// stamps the latched pose with the same number (see ProfileScanner::SetTriggerOutput).
  std::uint64_t sequence = 0;
  CellTime exposure_start{};
  CellTime exposure_end{};
  /// (y, z) in mm in the laser frame, one per sensor column. Invalid points hold NaN so that a
  /// caller that forgets `valid` fails loudly instead of using a fake point (and for that reason
  /// Profile has no operator==: NaN never compares equal).
  std::vector<Eigen::Vector2d> points_mm;
  /// 1 where the sensor measured a point, 0 where it did not (out of range, laser shadow, camera
  /// occlusion, grazing incidence, dark surface). Spikes are valid points: a real sensor cannot
  /// tell them apart, the algorithms must reject them.
  std::vector<std::uint8_t> valid;
  /// Received laser line intensity per column in [0, 1] (0 where invalid).
  std::vector<float> intensity;

  std::size_t size() const { return points_mm.size(); }
  std::size_t num_valid() const {
    std::size_t n = 0;
    for (const std::uint8_t v : valid) n += v;
    return n;
  }
  /// The instant the profile stands for (the trigger output pulse, see ProfileScanner).
  CellTime mid_exposure() const { return exposure_start + (exposure_end - exposure_start) / 2; }
};

/// Fixed properties of the sensor head.
struct ScannerInfo {
  int points_per_profile = 1280;
  double z_min_mm = 80.0;        ///< Near end of the measuring range.
  double z_max_mm = 130.0;       ///< Far end of the measuring range.
  double field_width_mm = 50.0;  ///< Width of the laser line at z_max_mm.
  double max_rate_hz = 4000.0;   ///< Highest free-running profile rate.
  CellDuration min_exposure = std::chrono::microseconds(10);
  CellDuration max_exposure = std::chrono::milliseconds(5);
};

/// A trigger output pulse: the instant the robot's position latch must sample.
struct ScannerTrigger {
  std::uint64_t sequence = 0;  ///< Same number as the Profile of this exposure.
  CellTime time{};             ///< Mid-exposure.
};

enum class ScannerMode {
  kIdle,         ///< No exposures except software snapshots.
  kFreeRunning,  ///< Exposing at a fixed rate; profiles go to the buffer.
};

/// Threading: every method may be called from any thread.
class ProfileScanner : public Driver {
 public:
  using Driver::Driver;

  virtual ScannerInfo info() const = 0;

  /// Exposure time of each profile. Throws DriverError(kInvalidArgument) outside
  /// [info().min_exposure, info().max_exposure] or above the current free-running period.
  virtual void SetExposure(CellDuration exposure) = 0;
  virtual CellDuration exposure() const = 0;

  /// Stop-and-look: triggers one exposure now (software trigger) and blocks on the cell clock
  /// until its profile is complete, then returns it. The profile does NOT go to the free-running
  /// buffer, but it does emit a trigger pulse (so that the latch buffer and the profile sequence
  /// numbers stay in step). Refused (kNotActive) unless ACTIVE, and (kInvalidTransition) while
  /// free-running.
  virtual Profile Snapshot() = 0;

  /// Starts exposing every 1/rate_hz seconds, the first exposure starting at the next clock
  /// tick. Each exposure emits one trigger pulse at mid-exposure and appends one profile to the
  /// buffer. Throws kInvalidArgument unless 0 < rate_hz <= info().max_rate_hz and the exposure
  /// fits in the period; kNotActive unless ACTIVE; kInvalidTransition if already free-running.
  virtual void StartFreeRunning(double rate_hz) = 0;
  /// Stops after the exposure in progress (no-op when idle). Buffered profiles stay readable.
  virtual void StopFreeRunning() = 0;
  virtual ScannerMode mode() const = 0;

  /// Removes and returns up to `max_count` buffered profiles, oldest first, in sequence order.
  /// Never blocks. The buffer holds `buffer_capacity()` profiles; when it overflows the oldest
  /// are dropped and counted in `dropped_profiles()` (a reader that falls behind sees a gap in
  /// the sequence numbers, never reordering).
  virtual std::vector<Profile> ReadProfiles(std::size_t max_count) = 0;
  /// Blocks on the cell clock until at least `count` profiles are buffered or `deadline` passes;
  /// returns whether they are.
  virtual bool WaitForProfiles(std::size_t count, CellTime deadline) = 0;
  virtual std::size_t buffer_capacity() const = 0;
  virtual std::uint64_t dropped_profiles() const = 0;
  /// The most recent complete profile of either mode (for operator views); sequence 0 if none.
  virtual Profile LatestProfile() const = 0;

  /// Connects the trigger output (the wire to the robot controller's latch input).
  ///
  /// Contract: `on_trigger` is called once per exposure, in sequence order, never concurrently
  /// with itself, with the mid-exposure instant, no later than one clock tick after that instant
  /// and before the profile of that exposure becomes readable. It runs on the scanner's
  /// (or the simulation's stepping) thread, so it must not block or call back into the scanner;
  /// it should only record (sequence, time), and the robot latches its pose AT `time` (not at
  /// the moment of the call). Replaces any previous connection; an empty function disconnects.
  virtual void SetTriggerOutput(std::function<void(const ScannerTrigger&)> on_trigger) = 0;
};

}  // namespace cellsrv
