// The Cell's motion commands: the lease and the robot's holder checked first, a stop always
// allowed, and the operations that move the robot (move_to, scan).

#include <cmath>
#include <thread>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "cell_internal.h"
#include "cellsrv/cell/cell.h"

namespace cellsrv {

using internal::CheckLinearSpeed;
using internal::CheckNotJogging;

namespace {

bool AtRest(const RobotState& s) {
  return s.mode != RobotMode::kMoving && s.mode != RobotMode::kJogging &&
         s.mode != RobotMode::kStopping;
}

}  // namespace

RobotState Cell::WaitForMotion(
    OperationContext& context, std::uint64_t motion_id,
    const std::function<std::optional<double>(const RobotState&)>& progress,
    const std::string& what) {
  Robot& r = hardware_->robot();
  RobotState s = r.ReadState();
  bool stop_sent = false;
  while (!(s.motion_id == motion_id && s.motion_status != MotionStatus::kRunning && AtRest(s))) {
    if (context.cancel_requested() && !stop_sent) {
      r.Stop();
      stop_sent = true;
    }
    // At shutdown the stop is sent and the operation ends at once: the ramp needs the cell
    // clock, which may be paused and never bring the robot to rest.
    if (stop_sent && context.shutting_down()) context.ThrowCancelled(what);
    if (const auto percent = progress(s)) {
      context.ReportProgress(stop_sent ? "stopping" : "moving", *percent);
    }
    std::this_thread::sleep_for(internal::kPollPeriod);
    s = r.ReadState();
  }
  if (stop_sent || context.cancel_requested()) context.ThrowCancelled(what + "; the robot stopped");
  if (s.motion_status == MotionStatus::kStopped) {
    throw Error(ErrorCode::kAborted, "MOTION_STOPPED",
                fmt::format("{} was stopped before it reached its target", what));
  }
  if (s.motion_status == MotionStatus::kAborted) {
    throw Error(ErrorCode::kAborted, "MOTION_ABORTED",
                fmt::format("{} was aborted (protective stop {}, e-stop {})", what,
                            s.faults.protective_stop, s.faults.emergency_stop));
  }
  return s;
}

void Cell::StopAndRestoreTool(const Pose& tool, const char* what) {
  Robot& robot = hardware_->robot();
  ProfileScanner& scanner = hardware_->scanner();
  robot.Stop();
  robot.WaitMotionDone(std::chrono::seconds(5));
  if (scanner.state() == Lifecycle::kActive && scanner.mode() == ScannerMode::kFreeRunning) {
    scanner.StopFreeRunning();
  }
  try {
    robot.SetTool(tool);
  } catch (const std::exception& e) {
    spdlog::error("{} could not restore the tool: {}", what, e.what());
  }
}

OperationSnapshot Cell::StartMoveTo(const MoveRequest& request, const CommandContext& command) {
  const bool to_pose = std::holds_alternative<Pose>(request.target);
  if (request.linear && !to_pose) {
    throw Error(ErrorCode::kInvalidArgument, "LINEAR_NEEDS_POSE",
                "a linear move needs a base_tool_pose target, not joints", "kind");
  }
  if (request.linear && request.speed_fraction) {
    throw Error(ErrorCode::kInvalidArgument, "FIELD_NOT_APPLICABLE",
                "speed_fraction is for joint moves; a linear move takes speed_mm_per_s",
                "speed_fraction");
  }
  if (!request.linear && request.speed_mm_per_s) {
    throw Error(ErrorCode::kInvalidArgument, "FIELD_NOT_APPLICABLE",
                "speed_mm_per_s is for linear moves; a joint move takes speed_fraction",
                "speed_mm_per_s");
  }
  const double speed_fraction = request.speed_fraction.value_or(0.25);
  if (!(speed_fraction > 0.0 && speed_fraction <= 1.0)) {
    throw Error(ErrorCode::kInvalidArgument, "INVALID_SPEED",
                fmt::format("speed_fraction must be in (0, 1], got {}", speed_fraction),
                "speed_fraction");
  }
  const double speed_mm_per_s =
      CheckLinearSpeed(request.speed_mm_per_s.value_or(50.0), "speed_mm_per_s");
  const bool detach = Detach(command);

  std::lock_guard lock(devices_mutex_);
  CheckCommand(command, "MoveTo", kRobotDevice);
  Robot& arm = hardware_->robot();
  const RobotState start = arm.ReadState();
  CheckNotJogging(start);
  // Validation before motion: the robot checks reach, limits and (for linear paths)
  // singularities and throws DriverError without moving.
  std::uint64_t motion_id = 0;
  Eigen::Vector3d target_position = Eigen::Vector3d::Zero();
  JointVector target_joints = JointVector::Zero();
  if (to_pose) {
    const Pose& pose = std::get<Pose>(request.target);
    arm.CheckReachable(pose).ThrowIfUnreachable();
    target_position = pose.position_mm;
    if (request.linear) {
      CartesianMotion motion;
      motion.speed_mm_per_s = speed_mm_per_s;
      motion_id = arm.MoveLinear(pose, motion);
    } else {
      JointMotion motion;
      motion.speed_fraction = speed_fraction;
      motion_id = arm.MoveJointsToPose(pose, motion);
    }
  } else {
    target_joints = std::get<JointVector>(request.target);
    arm.CheckJoints(target_joints).ThrowIfUnreachable();
    JointMotion motion;
    motion.speed_fraction = speed_fraction;
    motion_id = arm.MoveJoints(target_joints, motion);
  }

  const double start_distance = to_pose ? (start.T_base_tool.position_mm - target_position).norm()
                                        : (start.joints - target_joints).norm();
  try {
    return operations_.Start(
        {.kind = "move_to",
         .target = to_pose ? "pose" : "joints",
         .result_type = OperationResultType("move_to"),
         .devices = {kRobotDevice},
         .lease_id = command.lease_id,
         .detached = detach},
        [this, motion_id, to_pose, target_position, target_joints,
         start_distance](OperationContext& context) -> std::any {
          const auto progress = [&](const RobotState& s) {
            const double remaining = to_pose ? (s.T_base_tool.position_mm - target_position).norm()
                                             : (s.joints - target_joints).norm();
            return start_distance > 0 ? 100.0 * (1.0 - remaining / start_distance) : 0.0;
          };
          MoveResult result;
          result.final_state = WaitForMotion(context, motion_id, progress, "the move");
          result.position_error_mm =
              to_pose ? (result.final_state.T_base_tool.position_mm - target_position).norm() : 0.0;
          return result;
        });
  } catch (...) {
    // The operation could not start (shutting down): do not leave the robot moving unowned.
    arm.Stop();
    throw;
  }
}

OperationSnapshot Cell::StartScan(const ScanRequest& request, const CommandContext& command) {
  CheckLinearSpeed(request.speed_mm_per_s, "speed_mm_per_s");
  const double max_rate = hardware_->scanner().info().max_rate_hz;
  if (!(std::isfinite(request.rate_hz) && request.rate_hz > 0.0 && request.rate_hz <= max_rate)) {
    throw Error(ErrorCode::kInvalidArgument, "INVALID_RATE",
                fmt::format("rate_hz must be greater than 0 and at most {}, got {}", max_rate,
                            request.rate_hz),
                "rate_hz");
  }
  const bool detach = Detach(command);

  std::lock_guard lock(devices_mutex_);
  CheckCommand(command, "Scan", kRobotDevice);
  CheckCommand(command, "Scan", kScannerDevice);
  Robot& arm = hardware_->robot();
  ProfileScanner& scanner = hardware_->scanner();
  CheckNotJogging(arm.ReadState());
  if (scanner.mode() == ScannerMode::kFreeRunning) {
    throw Error(ErrorCode::kFailedPrecondition, "SCANNER_RUNNING",
                "the scanner is free-running; stop it (StopProfileScanner) before a scan");
  }
  arm.CheckReachable(request.T_base_tool).ThrowIfUnreachable();
  // Every profile from the scanner's start on is the scan's: the reader opens first.
  auto reader = std::make_shared<PairedScans::Reader>(paired_scans_->OpenReader());
  const std::uint64_t dropped_before = scanner.dropped_profiles();
  const std::uint64_t first_sequence = scanner.LatestProfile().sequence + 1;
  scanner.StartFreeRunning(request.rate_hz);
  std::uint64_t motion_id = 0;
  try {
    CartesianMotion motion;
    motion.speed_mm_per_s = request.speed_mm_per_s;
    motion_id = arm.MoveLinear(request.T_base_tool, motion);
  } catch (...) {
    scanner.StopFreeRunning();
    throw;
  }
  const Eigen::Vector3d start_position = arm.ReadState().T_base_tool.position_mm;
  const Eigen::Vector3d target = request.T_base_tool.position_mm;
  const double length = (target - start_position).norm();
  const CellDuration pose_timeout = options_.scans.pose_timeout;
  try {
    return operations_.Start(
        {.kind = "scan",
         .target = "linear",
         .result_type = OperationResultType("scan"),
         .devices = {kRobotDevice, kScannerDevice},
         .lease_id = command.lease_id,
         .detached = detach},
        [this, reader, motion_id, target, length, dropped_before, first_sequence,
         pose_timeout](OperationContext& context) -> std::any {
          ProfileScanner& scan_head = hardware_->scanner();
          ScanResult result;
          result.first_sequence = first_sequence;
          CellTime first_time{};
          CellTime last_time{};
          const auto consume = [&](const std::vector<ScanSample>& samples) {
            for (const ScanSample& sample : samples) {
              if (sample.profile.sequence < first_sequence) continue;
              if (result.profile_count == 0) first_time = sample.profile.mid_exposure();
              last_time = sample.profile.mid_exposure();
              ++result.profile_count;
              result.last_sequence = sample.profile.sequence;
              if (!sample.pose) ++result.unpaired_count;
            }
          };
          try {
            const auto progress = [&](const RobotState& s) {
              consume(reader->Read(4096, std::chrono::steady_clock::now()));
              const double remaining = (s.T_base_tool.position_mm - target).norm();
              return length > 0 ? 95.0 * (1.0 - remaining / length) : 0.0;
            };
            WaitForMotion(context, motion_id, progress, "the scan");
          } catch (...) {
            scan_head.StopFreeRunning();
            throw;
          }
          scan_head.StopFreeRunning();
          // The last profiles wait for their latched poses (late, up to the pose timeout).
          const std::uint64_t last_sequence = scan_head.LatestProfile().sequence;
          context.ReportProgress("pairing the last profiles", 95.0);
          // PairedScans gives every profile up after the pose timeout, so by twice that (cell
          // time) the last one has come through, paired or not.
          const internal::PairingDeadline pairing_deadline(hardware_->clock().now(), pose_timeout);
          while (result.last_sequence < last_sequence) {
            context.ThrowIfCancelled("the scan");
            if (context.shutting_down() || pairing_deadline.Passed(hardware_->clock().now())) {
              throw Error(ErrorCode::kDeadlineExceeded, "SCAN_INCOMPLETE",
                          fmt::format("the scan's last profiles ({} to {}) did not come through "
                                      "the pairing in time",
                                      result.last_sequence + 1, last_sequence));
            }
            consume(reader->Read(4096, std::chrono::steady_clock::now() + internal::kPollPeriod));
          }
          result.dropped_count =
              static_cast<std::int64_t>(scan_head.dropped_profiles() - dropped_before);
          result.duration = last_time - first_time;
          return result;
        });
  } catch (...) {
    arm.Stop();
    scanner.StopFreeRunning();
    throw;
  }
}

RobotState Cell::Jog(const JogCommand& jog, const CommandContext& command) {
  std::lock_guard lock(devices_mutex_);
  CheckCommand(command, "Jog", kRobotDevice);
  hardware_->robot().Jog(jog);
  return hardware_->robot().ReadState();
}

StopResult Cell::Stop() {
  // No lock: a stop is always allowed and must not wait for anyone.
  hardware_->robot().Stop();
  StopResult result;
  result.cancelled_operation = operations_.MotionOperation();
  if (!result.cancelled_operation.empty()) {
    try {
      operations_.Cancel(result.cancelled_operation);
    } catch (const Error&) {
      // It finished in between; nothing to cancel.
    }
  }
  spdlog::info("stop requested{}",
               result.cancelled_operation.empty()
                   ? ""
                   : " (cancelling operations/" + result.cancelled_operation + ")");
  result.state = hardware_->robot().ReadState();
  return result;
}

RobotState Cell::ResetProtectiveStop(const CommandContext& command) {
  std::lock_guard lock(devices_mutex_);
  CheckCommand(command, "ResetProtectiveStop", kRobotDevice);
  hardware_->robot().ResetProtectiveStop();
  return hardware_->robot().ReadState();
}

RobotState Cell::SetTool(const Pose& T_wrist_tool, const CommandContext& command) {
  std::lock_guard lock(devices_mutex_);
  CheckCommand(command, "SetTool", kRobotDevice);
  hardware_->robot().SetTool(T_wrist_tool);
  return hardware_->robot().ReadState();
}

}  // namespace cellsrv
