// What the calibration procedures share: their motions and sweeps, the ids and the storing of
// their results, activation, and the re-check (docs/calibration.md).

#include <algorithm>
#include <cmath>
#include <thread>

#include <fmt/chrono.h>
#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "cell_internal.h"
#include "cellsrv/cell/cell.h"
#include "cellsrv/storage/database.h"
#include "cellsrv/storage/errors.h"

namespace cellsrv {

namespace {

// Speed of the moves between sweeps and poses [mm/s].
constexpr double kTransferSpeedMmPerS = 50.0;
constexpr double kDescentSpeedMmPerS = 25.0;
// Joint speed of a leg made as a joint move, a fraction of each joint's maximum.
constexpr double kLegSpeedFraction = 0.1;

}  // namespace

Eigen::Matrix3d ReferenceFlangeOrientation() {
  Eigen::Matrix3d R;
  R.col(0) = Eigen::Vector3d::UnitX();
  R.col(1) = -Eigen::Vector3d::UnitY();
  R.col(2) = -Eigen::Vector3d::UnitZ();
  return R;
}

std::vector<Eigen::Matrix3d> CalibrationOrientations(int count, double max_tilt_rad) {
  const Eigen::Matrix3d R_ref = ReferenceFlangeOrientation();
  const auto tilt = [&](double axis_deg) -> Eigen::Matrix3d {
    const double a = DegToRad(axis_deg);
    return Eigen::AngleAxisd(max_tilt_rad, Eigen::Vector3d(std::cos(a), std::sin(a), 0.0))
               .toRotationMatrix() *
           R_ref;
  };
  const auto turn = [&](double deg) -> Eigen::Matrix3d {
    return Eigen::AngleAxisd(DegToRad(deg), Eigen::Vector3d::UnitZ()).toRotationMatrix() * R_ref;
  };
  const std::vector<Eigen::Matrix3d> all{tilt(0.0),   tilt(90.0),   turn(90.0),  tilt(180.0),
                                         tilt(270.0), turn(-90.0),  turn(45.0),  turn(-45.0),
                                         tilt(45.0),  tilt(135.0),  tilt(225.0), tilt(315.0),
                                         turn(135.0), turn(-135.0), turn(180.0)};
  const auto n = static_cast<std::size_t>(std::clamp(count, 0, kMaxCalibrationOrientations));
  return {all.begin(), all.begin() + static_cast<std::ptrdiff_t>(n)};
}

void Cell::WaitCellTime(OperationContext& context, CellDuration duration, const std::string& what) {
  Clock& clock = hardware_->clock();
  const CellTime until = clock.now() + duration;
  while (clock.now() < until) {
    context.ThrowIfCancelled(what);
    if (context.shutting_down()) context.ThrowCancelled(what);
    std::this_thread::sleep_for(internal::kPollPeriod);
  }
}

void Cell::MoveWristTo(OperationContext& context, const Eigen::Isometry3d& T_base_wrist,
                       bool linear, double speed, const std::string& what) {
  context.ThrowIfCancelled(what);
  Robot& arm = hardware_->robot();
  const Pose target = Pose::FromIsometry(T_base_wrist * arm.tool().ToIsometry());
  arm.CheckReachable(target).ThrowIfUnreachable();
  std::uint64_t motion_id = 0;
  if (linear) {
    CartesianMotion motion;
    motion.speed_mm_per_s = speed;
    motion_id = arm.MoveLinear(target, motion);
  } else {
    JointMotion motion;
    motion.speed_fraction = speed;
    motion_id = arm.MoveJointsToPose(target, motion);
  }
  WaitForMotion(
      context, motion_id, [](const RobotState&) { return std::optional<double>(); }, what);
}

void Cell::ApproachWrist(OperationContext& context, const Eigen::Isometry3d& T_base_wrist,
                         double clearance_mm) {
  const Eigen::Isometry3d now = hardware_->robot().ReadState().T_base_wrist.ToIsometry();
  const Eigen::Translation3d up(0.0, 0.0, clearance_mm);
  // Already there (the next pose of a servo, or a sweep starting where the last one ended).
  if ((now.translation() - T_base_wrist.translation()).norm() < 1e-3 &&
      Eigen::AngleAxisd(now.rotation().transpose() * T_base_wrist.rotation()).angle() < 1e-6) {
    return;
  }
  // The short straight legs up and down; one the controller refuses at a wrist singularity
  // (checked before it moves) is made as a joint move, which for a few centimetres is nearly
  // straight and passes the singularity by turning the wrist.
  const auto leg = [&](const Eigen::Isometry3d& target, double speed, const std::string& what) {
    try {
      MoveWristTo(context, target, true, speed, what);
    } catch (const DriverError& e) {
      if (e.reason() != DriverErrorReason::kSingular) throw;
      spdlog::info("{} as a joint move: {}", what, e.what());
      MoveWristTo(context, target, false, kLegSpeedFraction, what);
    }
  };
  leg(up * now, kTransferSpeedMmPerS, "the retract");
  MoveWristTo(context, up * T_base_wrist, false, 0.25, "the transfer");
  leg(T_base_wrist, kDescentSpeedMmPerS, "the approach");
}

LaserSweepRecord Cell::SweepLaser(OperationContext& context, const Eigen::Isometry3d& start,
                                  const Eigen::Isometry3d& end, double speed_mm_per_s,
                                  double rate_hz, const std::string& stage) {
  LaserSweepRecord record;
  record.stage = stage;
  record.sweep.orientation_stage = stage == "orientation";
  const SweepSequences sequences =
      SweepProfiles(context, start, end, speed_mm_per_s, rate_hz, stage, [&](const ScanSample& s) {
        calibration::SweepProfile profile;
        profile.sequence = s.profile.sequence;
        profile.T_base_wrist = s.pose->T_base_wrist.ToIsometry();
        for (std::size_t i = 0; i < s.profile.size(); ++i) {
          if (s.profile.valid[i]) profile.points_yz_mm.push_back(s.profile.points_mm[i]);
        }
        record.sweep.profiles.push_back(std::move(profile));
      });
  record.first_sequence = sequences.first;
  record.last_sequence = sequences.last;
  record.unpaired_profiles = sequences.unpaired;
  return record;
}

Cell::SweepSequences Cell::SweepProfiles(OperationContext& context, const Eigen::Isometry3d& start,
                                         const Eigen::Isometry3d& end, double speed_mm_per_s,
                                         double rate_hz, const std::string& stage,
                                         const std::function<void(const ScanSample&)>& paired) {
  ApproachWrist(context, start, 30.0);
  // The arm rings for a while after a transfer; the sweep starts once it is still.
  WaitCellTime(context, robot_settle_time(), "the sweep");
  ProfileScanner& scanner = hardware_->scanner();
  const auto check_scanner = [&] {
    if (scanner.state() != Lifecycle::kActive) {
      throw Error(
          ErrorCode::kFailedPrecondition, "SCANNER_FAULT",
          fmt::format("the scanner is {} during the {} sweep{}; nothing was stored",
                      LifecycleName(scanner.state()), stage,
                      scanner.fault_reason().empty() ? "" : " (" + scanner.fault_reason() + ")"));
    }
  };
  check_scanner();
  SweepSequences sequences;
  PairedScans::Reader reader = paired_scans_->OpenReader();
  sequences.first = scanner.LatestProfile().sequence + 1;
  std::uint64_t last_read = 0;
  const auto consume = [&](const std::vector<ScanSample>& samples) {
    for (const ScanSample& sample : samples) {
      if (sample.profile.sequence < sequences.first) continue;
      last_read = sample.profile.sequence;
      if (!sample.pose) {
        ++sequences.unpaired;
        continue;
      }
      paired(sample);
    }
  };
  scanner.StartFreeRunning(rate_hz);
  try {
    Robot& arm = hardware_->robot();
    CartesianMotion motion;
    motion.speed_mm_per_s = speed_mm_per_s;
    const Pose target = Pose::FromIsometry(end * arm.tool().ToIsometry());
    arm.CheckReachable(target).ThrowIfUnreachable();
    const std::uint64_t motion_id = arm.MoveLinear(target, motion);
    WaitForMotion(
        context, motion_id,
        [&](const RobotState&) {
          consume(reader.Read(4096, std::chrono::steady_clock::now()));
          return std::optional<double>();
        },
        "the sweep");
  } catch (...) {
    if (scanner.state() == Lifecycle::kActive) scanner.StopFreeRunning();
    throw;
  }
  check_scanner();
  scanner.StopFreeRunning();
  sequences.last = scanner.LatestProfile().sequence;
  // The last profiles wait for their late latched poses (PairedScans gives up on a pose after
  // its timeout, so by twice that every profile has come through, paired or not).
  const internal::PairingDeadline deadline(hardware_->clock().now(), options_.scans.pose_timeout);
  while (last_read < sequences.last) {
    context.ThrowIfCancelled("the sweep");
    if (context.shutting_down() || deadline.Passed(hardware_->clock().now())) {
      throw Error(ErrorCode::kDeadlineExceeded, "SCAN_INCOMPLETE",
                  fmt::format("the sweep's last profiles ({} to {}) did not come through the "
                              "pairing in time",
                              last_read + 1, sequences.last));
    }
    consume(reader.Read(4096, std::chrono::steady_clock::now() + internal::kPollPeriod));
  }
  return sequences;
}

std::string Cell::NewCalibrationId(const std::string& prefix, const std::string& requested) {
  return WithDatabase([&](storage::Database& db) {
    storage::CalibrationRepository calibrations(db);
    const auto taken = [&](const std::string& id) {
      try {
        calibrations.Get(id);
        return true;
      } catch (const storage::NotFoundError&) {
        return false;
      }
    };
    return internal::NewResourceId(prefix, requested, "calibration_id", "calibrations",
                                   "CALIBRATION_EXISTS",
                                   "calibrations are immutable versions, choose another id", taken);
  });
}

storage::Calibration Cell::StoreCalibration(const storage::Calibration& calibration,
                                            bool keep_current) {
  storage::Calibration stored = WithDatabase([&](storage::Database& db) {
    return storage::CalibrationRepository(db).Create(
        calibration,
        keep_current ? storage::Activation::kKeepCurrent : storage::Activation::kActivate);
  });
  if (stored.active && stored.kind == storage::CalibrationKind::kTool) {
    // The procedure holds the robot, so the tool can be set now; nothing else moves it.
    hardware_->robot().SetTool(*stored.T_wrist_x);
  }
  spdlog::info("stored calibrations/{} ({}, {})", stored.id, storage::ToString(stored.kind),
               stored.active ? "active" : "kept the current one active");
  return stored;
}

storage::Calibration Cell::ActivateCalibration(const std::string& id,
                                               const CommandContext& command) {
  storage::Calibration calibration = WithDatabase(
      [&](storage::Database& db) { return storage::CalibrationRepository(db).Get(id); });
  if (calibration.kind != storage::CalibrationKind::kTool) {
    WithDatabase([&](storage::Database& db) { storage::CalibrationRepository(db).Activate(id); });
    calibration.active = true;
    return calibration;
  }
  std::lock_guard lock(devices_mutex_);
  CheckCommand(command, "ActivateCalibration", kRobotDevice);
  Robot& arm = hardware_->robot();
  internal::CheckNotJogging(arm.ReadState());
  const Pose previous = arm.tool();
  arm.SetTool(*calibration.T_wrist_x);
  try {
    WithDatabase([&](storage::Database& db) { storage::CalibrationRepository(db).Activate(id); });
  } catch (...) {
    arm.SetTool(previous);
    throw;
  }
  calibration.active = true;
  return calibration;
}

OperationSnapshot Cell::StartVerifyCalibration(const VerifyCalibrationRequest& request,
                                               const CommandContext& command) {
  if (!(std::isfinite(request.tolerance_mm) && request.tolerance_mm > 0.0 &&
        request.tolerance_mm <= 10.0)) {
    throw Error(ErrorCode::kInvalidArgument, "INVALID_TOLERANCE",
                fmt::format("tolerance_mm must be in (0, 10], got {}", request.tolerance_mm),
                "tolerance_mm");
  }
  storage::Calibration calibration = WithDatabase([&](storage::Database& db) {
    storage::CalibrationRepository calibrations(db);
    if (!request.calibration_id.empty()) return calibrations.Get(request.calibration_id);
    if (!request.kind) {
      throw Error(ErrorCode::kInvalidArgument, "REQUIRED_FIELD_MISSING",
                  "name or kind is required: which calibration to verify", "kind");
    }
    return calibrations.GetActive(*request.kind);
  });
  if (calibration.kind == storage::CalibrationKind::kOverheadCamera) {
    throw Error(ErrorCode::kInvalidArgument, "VERIFY_NOT_SUPPORTED",
                "only laser and tool calibrations have a re-check; recalibrate the overhead "
                "camera (CalibrateOverheadCamera)",
                "name");
  }
  const bool laser = calibration.kind == storage::CalibrationKind::kLaser;
  std::vector<std::string> devices{kRobotDevice};
  if (laser) {
    devices.emplace_back(kScannerDevice);
  } else {
    devices.push_back(CameraDevice(options_.calibration.tool_camera_a));
    devices.push_back(CameraDevice(options_.calibration.tool_camera_b));
  }
  const bool detach = Detach(command);
  std::lock_guard lock(devices_mutex_);
  for (const std::string& device : devices) CheckCommand(command, "VerifyCalibration", device);
  internal::CheckNotJogging(hardware_->robot().ReadState());
  if (laser && hardware_->scanner().mode() == ScannerMode::kFreeRunning) {
    throw Error(ErrorCode::kFailedPrecondition, "SCANNER_RUNNING",
                "the scanner is free-running; stop it (StopProfileScanner) first");
  }
  return operations_.Start({.kind = "verify_calibration",
                            .target = storage::CalibrationRepository::ResourceName(calibration.id),
                            .result_type = OperationResultType("verify_calibration"),
                            .devices = devices,
                            .lease_id = command.lease_id,
                            .detached = detach},
                           [this, calibration, laser, tolerance = request.tolerance_mm](
                               OperationContext& context) -> std::any {
                             return laser ? VerifyLaser(context, calibration, tolerance)
                                          : VerifyTool(context, calibration, tolerance);
                           });
}

}  // namespace cellsrv
