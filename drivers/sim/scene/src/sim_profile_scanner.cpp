#include "cellsrv/drivers/sim/scene/sim_profile_scanner.h"

#include <algorithm>
#include <cmath>
#include <string>
#include <utility>
#include <vector>

namespace cellsrv::sim {
namespace {

std::string Microseconds(CellDuration d) {
  return std::to_string(std::chrono::duration<double, std::micro>(d).count()) + " us";
}

}  // namespace

SimProfileScanner::SimProfileScanner(std::string id, Clock& clock, const Scene& scene,
                                     const SimProfileScannerSettings& settings,
                                     LaserPoseSource pose_source)
    : ProfileScanner(std::move(id), "scanner", "laser line scanner (simulated)"),
      clock_(clock),
      model_(scene, settings.model),
      settings_(settings),
      pose_source_(std::move(pose_source)),
      lifecycle_(this->id()),
      exposure_(settings.exposure) {
  if (!pose_source_) throw std::invalid_argument("SimProfileScanner: no pose source");
  if (!(settings.max_rate_hz >= 2000.0) || settings.buffer_capacity == 0) {
    throw std::invalid_argument(
        "SimProfileScanner: max_rate_hz must be >= 2000 and the buffer "
        "capacity > 0, got " +
        std::to_string(settings.max_rate_hz));
  }
  const ScannerInfo limits = info();
  if (exposure_ < limits.min_exposure || exposure_ > limits.max_exposure) {
    throw std::invalid_argument("SimProfileScanner: exposure " + Microseconds(exposure_) +
                                " outside [" + Microseconds(limits.min_exposure) + ", " +
                                Microseconds(limits.max_exposure) + "]");
  }
}

Lifecycle SimProfileScanner::state() const {
  std::lock_guard lock(mutex_);
  return lifecycle_.state();
}
std::string SimProfileScanner::fault_reason() const {
  std::lock_guard lock(mutex_);
  return lifecycle_.fault_reason();
}
void SimProfileScanner::Configure() {
  std::lock_guard lock(mutex_);
  lifecycle_.Configure();
}
void SimProfileScanner::Activate() {
  std::lock_guard lock(mutex_);
  lifecycle_.Activate();
}
void SimProfileScanner::Deactivate() {
  std::lock_guard lock(mutex_);
  lifecycle_.Deactivate();
  StopLocked();
}
void SimProfileScanner::Reset() {
  std::lock_guard lock(mutex_);
  if (disconnected_ && lifecycle_.state() == Lifecycle::kFault) {
    throw DriverError(DriverErrorReason::kLinkLost,
                      "Reset of scanner '" + id() + "' refused: the sensor head is disconnected");
  }
  lifecycle_.Reset();
}

void SimProfileScanner::StopLocked() {
  mode_ = ScannerMode::kIdle;
  pending_snapshot_.reset();
}

ScannerInfo SimProfileScanner::info() const {
  ScannerInfo info = model_.info();
  info.max_rate_hz = settings_.max_rate_hz;
  return info;
}

void SimProfileScanner::SetExposure(CellDuration exposure) {
  const ScannerInfo limits = info();
  std::lock_guard lock(mutex_);
  lifecycle_.RequireConfigured();
  if (exposure < limits.min_exposure || exposure > limits.max_exposure ||
      (mode_ == ScannerMode::kFreeRunning && exposure > period_)) {
    throw DriverError(DriverErrorReason::kInvalidArgument,
                      "SetExposure: " + Microseconds(exposure) + " outside [" +
                          Microseconds(limits.min_exposure) + ", " +
                          Microseconds(limits.max_exposure) + "] or above the period");
  }
  exposure_ = exposure;
}
CellDuration SimProfileScanner::exposure() const {
  std::lock_guard lock(mutex_);
  return exposure_;
}

Profile SimProfileScanner::Snapshot() {
  CellTime deadline;
  {
    std::lock_guard lock(mutex_);
    lifecycle_.RequireActive("Snapshot");
    if (mode_ == ScannerMode::kFreeRunning || pending_snapshot_) {
      throw DriverError(DriverErrorReason::kInvalidTransition,
                        "Snapshot of scanner '" + id() +
                            "' refused: it is free-running or "
                            "another snapshot is pending");
    }
    const CellTime start = clock_.now();
    pending_snapshot_ = Exposure{next_sequence_++, start, true};
    snapshot_result_.reset();
    deadline = start + exposure_ + std::chrono::seconds(1);
  }
  clock_.WaitUntil(
      [this] {
        std::lock_guard lock(mutex_);
        return snapshot_result_.has_value() || lifecycle_.state() != Lifecycle::kActive;
      },
      deadline);
  std::lock_guard lock(mutex_);
  if (!snapshot_result_) {
    pending_snapshot_.reset();
    lifecycle_.RequireActive("Snapshot");  // throws the lifecycle's reason when that ended it
    throw DriverError(DriverErrorReason::kNotActive,
                      "Snapshot of scanner '" + id() + "' timed out (is the clock running?)");
  }
  Profile profile = std::move(*snapshot_result_);
  snapshot_result_.reset();
  return profile;
}

void SimProfileScanner::StartFreeRunning(double rate_hz) {
  std::lock_guard lock(mutex_);
  lifecycle_.RequireActive("StartFreeRunning");
  if (!(rate_hz > 0.0) || rate_hz > settings_.max_rate_hz) {
    throw DriverError(DriverErrorReason::kInvalidArgument,
                      "StartFreeRunning: rate_hz " + std::to_string(rate_hz) + " outside (0, " +
                          std::to_string(settings_.max_rate_hz) + "]");
  }
  const CellDuration period = SecondsToDuration(1.0 / rate_hz);
  if (exposure_ > period) {
    throw DriverError(DriverErrorReason::kInvalidArgument,
                      "StartFreeRunning: exposure " + Microseconds(exposure_) +
                          " does not fit the period " + Microseconds(period));
  }
  if (mode_ == ScannerMode::kFreeRunning || pending_snapshot_) {
    throw DriverError(DriverErrorReason::kInvalidTransition,
                      "StartFreeRunning: scanner '" + id() + "' is already exposing");
  }
  mode_ = ScannerMode::kFreeRunning;
  period_ = period;
  next_start_ = clock_.now();
}

void SimProfileScanner::StopFreeRunning() {
  std::lock_guard lock(mutex_);
  mode_ = ScannerMode::kIdle;
}
ScannerMode SimProfileScanner::mode() const {
  std::lock_guard lock(mutex_);
  return mode_;
}

std::vector<Profile> SimProfileScanner::ReadProfiles(std::size_t max_count) {
  std::lock_guard lock(mutex_);
  lifecycle_.RequireConfigured();
  std::vector<Profile> out;
  while (!buffer_.empty() && out.size() < max_count) {
    out.push_back(std::move(buffer_.front()));
    buffer_.pop_front();
  }
  return out;
}

bool SimProfileScanner::WaitForProfiles(std::size_t count, CellTime deadline) {
  {
    std::lock_guard lock(mutex_);
    lifecycle_.RequireConfigured();
  }
  return clock_.WaitUntil(
      [this, count] {
        std::lock_guard lock(mutex_);
        return buffer_.size() >= count;
      },
      deadline);
}

std::size_t SimProfileScanner::buffer_capacity() const { return settings_.buffer_capacity; }
std::uint64_t SimProfileScanner::dropped_profiles() const {
  std::lock_guard lock(mutex_);
  return dropped_;
}
Profile SimProfileScanner::LatestProfile() const {
  std::lock_guard lock(mutex_);
  return latest_;
}
void SimProfileScanner::SetTriggerOutput(std::function<void(const ScannerTrigger&)> on_trigger) {
  std::lock_guard lock(mutex_);
  on_trigger_ = std::move(on_trigger);
}

void SimProfileScanner::Step(CellTime now) {
  std::vector<Exposure> due;
  std::function<void(const ScannerTrigger&)> trigger;
  CellDuration exposure;
  LaserScannerFaults faults;
  CellTime dropout_until;
  {
    std::lock_guard lock(mutex_);
    exposure = exposure_;
    if (lifecycle_.state() == Lifecycle::kActive) {
      if (mode_ == ScannerMode::kFreeRunning) {
        while (next_start_ + exposure / 2 <= now) {
          due.push_back({next_sequence_++, next_start_, false});
          next_start_ += period_;
        }
      }
      if (pending_snapshot_ && pending_snapshot_->start + exposure / 2 <= now) {
        due.push_back(*pending_snapshot_);
        pending_snapshot_.reset();
      }
    }
    trigger = on_trigger_;
    faults = faults_;
    dropout_until = dropout_until_;
  }
  // Measure outside the lock: callbacks must not run under it, and readers keep reading.
  std::vector<Measured> measured;
  measured.reserve(due.size());
  for (const Exposure& e : due) {
    const CellTime mid = e.start + exposure / 2;
    if (trigger) trigger(ScannerTrigger{e.sequence, mid});
    const Eigen::Isometry3d T_world_laser = pose_source_(mid);
    LaserScannerFaults f = faults;
    f.dropout_burst = e.start < dropout_until;
    Measured m{Profile{}, e.snapshot};
    model_.Measure(T_world_laser, e.sequence, m.profile, f);
    m.profile.exposure_start = e.start;
    m.profile.exposure_end = e.start + exposure;
    measured.push_back(std::move(m));
  }
  std::lock_guard lock(mutex_);
  for (Measured& m : measured) measured_.push_back(std::move(m));
  while (!measured_.empty() && measured_.front().profile.exposure_end <= now) {
    Measured& m = measured_.front();
    latest_ = m.profile;
    if (m.snapshot) {
      snapshot_result_ = std::move(m.profile);
    } else {
      if (buffer_.size() == settings_.buffer_capacity) {
        buffer_.pop_front();
        ++dropped_;
      }
      buffer_.push_back(std::move(m.profile));
    }
    measured_.pop_front();
  }
}

void SimProfileScanner::SetDisconnected(bool disconnected) {
  std::lock_guard lock(mutex_);
  disconnected_ = disconnected;
  if (disconnected) {
    lifecycle_.Fault("scanner '" + id() + "': sensor head disconnected");
    StopLocked();
  }
}

void SimProfileScanner::InjectDropoutBurst(CellDuration duration) {
  std::lock_guard lock(mutex_);
  dropout_until_ = clock_.now() + duration;
}

void SimProfileScanner::SetNoiseSigma(double sigma_mm) {
  std::lock_guard lock(mutex_);
  faults_.noise_sigma_override_mm = sigma_mm;
}

}  // namespace cellsrv::sim
