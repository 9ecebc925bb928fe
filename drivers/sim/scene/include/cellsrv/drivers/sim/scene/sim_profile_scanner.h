#pragma once

// The mock cell's laser line scanner driver: a ProfileScanner whose profiles come from
// LaserScannerModel, timed by the simulated cell clock.
//
// Time: SimProfileScanner is a SimDevice. Its owner registers it with the SimClock AFTER the
// robot (clock.AddDevice(scanner)), so that in each 4 ms cycle the arm has moved before the
// scanner looks. In Step(now) every exposure whose mid-exposure instant t falls in
// (now - cycle, now] is processed: the trigger output fires with (sequence, t), then the pose
// source is asked for the TRUE T_world_laser at t and the profile is measured. The profile
// becomes readable once now >= its exposure end.
//
// Pose source contract: `pose_source(t)` returns the true pose of the laser in the world at
// cell time t, with t in (now - one cycle, now] of the cycle being stepped. It is called on the
// stepping thread, never concurrently with itself, without any scanner lock held. The mock cell
// wires it to the simulated arm's physical flange times the true T_wrist_laser (TrueMounting).
//
// Fault injection (simulation API): SetDisconnected (FAULT until reconnected and Reset()),
// InjectDropoutBurst (every point invalid for a while), SetNoiseSigma.
//
// Threading: every public method is safe from any thread; one mutex guards the state, and no
// callback (trigger output, pose source) runs with it held.

#include <deque>
#include <functional>
#include <mutex>
#include <optional>
#include <string>

#include <Eigen/Geometry>

#include "cellsrv/drivers/clock.h"
#include "cellsrv/drivers/profile_scanner.h"
#include "cellsrv/drivers/sim/scene/laser_scanner_model.h"
#include "cellsrv/drivers/sim/sim_clock.h"

namespace cellsrv::sim {

struct SimProfileScannerSettings {
  LaserScannerSettings model;
  double max_rate_hz = 4000.0;
  CellDuration exposure = std::chrono::microseconds(100);
  std::size_t buffer_capacity = 100000;  ///< 50 s at 2 kHz.
};

using LaserPoseSource = std::function<Eigen::Isometry3d(CellTime t)>;

class SimProfileScanner final : public ProfileScanner, public SimDevice {
 public:
  /// `scene` and `clock` must outlive the scanner. `clock` is used for now() and waits; the
  /// owner registers the scanner with the SimClock that steps it. Throws std::invalid_argument
  /// for invalid settings.
  SimProfileScanner(std::string id, Clock& clock, const Scene& scene,
                    const SimProfileScannerSettings& settings, LaserPoseSource pose_source);

  // Driver.
  Lifecycle state() const override;
  std::string fault_reason() const override;
  void Configure() override;
  void Activate() override;
  void Deactivate() override;
  /// Throws DriverError(kLinkLost) while still disconnected.
  void Reset() override;

  // ProfileScanner.
  ScannerInfo info() const override;
  void SetExposure(CellDuration exposure) override;
  CellDuration exposure() const override;
  Profile Snapshot() override;
  void StartFreeRunning(double rate_hz) override;
  void StopFreeRunning() override;
  ScannerMode mode() const override;
  std::vector<Profile> ReadProfiles(std::size_t max_count) override;
  bool WaitForProfiles(std::size_t count, CellTime deadline) override;
  std::size_t buffer_capacity() const override;
  std::uint64_t dropped_profiles() const override;
  Profile LatestProfile() const override;
  void SetTriggerOutput(std::function<void(const ScannerTrigger&)> on_trigger) override;

  // SimDevice.
  void Step(CellTime now) override;

  // Simulation API.
  /// Cable pulled (true): FAULT at once, free-running stops, a pending snapshot fails.
  void SetDisconnected(bool disconnected);
  /// Every profile whose exposure starts before now + duration has no valid point.
  void InjectDropoutBurst(CellDuration duration);
  /// Replaces the configured range noise (>= 0); a negative value restores it.
  void SetNoiseSigma(double sigma_mm);
  const LaserScannerModel& model() const { return model_; }

 private:
  struct Exposure {
    std::uint64_t sequence;
    CellTime start;
    bool snapshot;
  };
  void StopLocked();

  Clock& clock_;
  const LaserScannerModel model_;
  const SimProfileScannerSettings settings_;
  const LaserPoseSource pose_source_;

  mutable std::mutex mutex_;
  LifecycleMachine lifecycle_;
  bool disconnected_ = false;
  CellDuration exposure_;
  ScannerMode mode_ = ScannerMode::kIdle;
  CellDuration period_{};
  CellTime next_start_{};
  std::uint64_t next_sequence_ = 1;
  std::optional<Exposure> pending_snapshot_;
  std::optional<Profile> snapshot_result_;
  struct Measured {
    Profile profile;
    bool snapshot;
  };
  std::deque<Measured> measured_;  // waiting for their exposure end
  std::deque<Profile> buffer_;
  std::uint64_t dropped_ = 0;
  Profile latest_;
  CellTime dropout_until_{};
  LaserScannerFaults faults_;
  std::function<void(const ScannerTrigger&)> on_trigger_;
};

}  // namespace cellsrv::sim
