// The Cell's motion commands: arbitration (one motion operation at a time, a stop always
// allowed) and the move_to operation.

#include <cmath>
#include <thread>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "server/cell/cell.h"

namespace cellsrv {

namespace {

// Polled in wall time, not on the cell clock: waiting on a paused simulated clock would step it.
constexpr auto kPollPeriod = std::chrono::milliseconds(4);

[[noreturn]] void ThrowRobotBusy(const std::string& motion_id) {
  throw Error(
      ErrorCode::kAborted, "ROBOT_BUSY",
      fmt::format("operations/{} moves the robot; stop it or wait for it first", motion_id));
}

bool AtRest(const RobotState& s) {
  return s.mode != RobotMode::kMoving && s.mode != RobotMode::kJogging &&
         s.mode != RobotMode::kStopping;
}

}  // namespace

OperationSnapshot Cell::StartMoveTo(const MoveRequest& request) {
  const bool to_pose = std::holds_alternative<Pose>(request.target);
  if (request.linear && !to_pose) {
    throw Error(ErrorCode::kInvalidArgument, "LINEAR_NEEDS_POSE",
                "a linear move needs a base_tool_pose target, not joints", "kind");
  }
  if (!request.linear && !(request.speed_fraction > 0.0 && request.speed_fraction <= 1.0)) {
    throw Error(ErrorCode::kInvalidArgument, "INVALID_SPEED",
                fmt::format("speed_fraction must be in (0, 1], got {}", request.speed_fraction),
                "speed_fraction");
  }
  if (request.linear && !(request.speed_mm_per_s > 0.0 && request.speed_mm_per_s <= 250.0)) {
    throw Error(ErrorCode::kInvalidArgument, "INVALID_SPEED",
                fmt::format("speed_mm_per_s must be in (0, 250], got {}", request.speed_mm_per_s),
                "speed_mm_per_s");
  }

  std::lock_guard lock(motion_mutex_);
  if (const auto busy = operations_.MotionOperation(); !busy.empty()) ThrowRobotBusy(busy);
  Robot& arm = robot();
  const RobotState start = arm.ReadState();
  if (start.mode == RobotMode::kJogging) {
    throw Error(ErrorCode::kAborted, "ROBOT_BUSY", "the robot is jogging; stop it first");
  }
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
      motion.speed_mm_per_s = request.speed_mm_per_s;
      motion_id = arm.MoveLinear(pose, motion);
    } else {
      JointMotion motion;
      motion.speed_fraction = request.speed_fraction;
      motion_id = arm.MoveJointsToPose(pose, motion);
    }
  } else {
    target_joints = std::get<JointVector>(request.target);
    arm.CheckJoints(target_joints).ThrowIfUnreachable();
    JointMotion motion;
    motion.speed_fraction = request.speed_fraction;
    motion_id = arm.MoveJoints(target_joints, motion);
  }

  const double start_distance = to_pose ? (start.T_base_tool.position_mm - target_position).norm()
                                        : (start.joints - target_joints).norm();
  try {
    return operations_.Start(
        {.kind = "move_to", .target = to_pose ? "pose" : "joints", .moves_robot = true},
        [this, motion_id, to_pose, target_position, target_joints,
         start_distance](OperationContext& context) -> std::any {
          Robot& r = robot();
          RobotState s = r.ReadState();
          bool stop_sent = false;
          while (!(s.motion_id == motion_id && s.motion_status != MotionStatus::kRunning &&
                   AtRest(s))) {
            if (context.cancel_requested() && !stop_sent) {
              r.Stop();
              stop_sent = true;
            }
            const double remaining = to_pose ? (s.T_base_tool.position_mm - target_position).norm()
                                             : (s.joints - target_joints).norm();
            context.ReportProgress(
                stop_sent ? "stopping" : "moving",
                start_distance > 0 ? 100.0 * (1.0 - remaining / start_distance) : 0.0);
            std::this_thread::sleep_for(kPollPeriod);
            s = r.ReadState();
          }
          if (stop_sent || context.cancel_requested()) {
            throw Error(ErrorCode::kCancelled, "CANCELLED", "move cancelled; the robot stopped");
          }
          if (s.motion_status == MotionStatus::kStopped) {
            throw Error(ErrorCode::kAborted, "MOTION_STOPPED",
                        "the move was stopped before it reached its target");
          }
          if (s.motion_status == MotionStatus::kAborted) {
            throw Error(ErrorCode::kAborted, "MOTION_ABORTED",
                        fmt::format("the move was aborted (protective stop {}, e-stop {})",
                                    s.faults.protective_stop, s.faults.emergency_stop));
          }
          MoveResult result;
          result.final_state = s;
          result.position_error_mm =
              to_pose ? (s.T_base_tool.position_mm - target_position).norm() : 0.0;
          return result;
        });
  } catch (...) {
    // The operation could not start (shutting down): do not leave the robot moving unowned.
    arm.Stop();
    throw;
  }
}

RobotState Cell::Jog(const JogCommand& command) {
  std::lock_guard lock(motion_mutex_);
  if (const auto busy = operations_.MotionOperation(); !busy.empty()) ThrowRobotBusy(busy);
  robot().Jog(command);
  return robot().ReadState();
}

StopResult Cell::Stop() {
  // No lock: a stop is always allowed and must not wait for anyone.
  robot().Stop();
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
  result.state = robot().ReadState();
  return result;
}

RobotState Cell::ResetProtectiveStop() {
  robot().ResetProtectiveStop();
  return robot().ReadState();
}

RobotState Cell::SetTool(const Pose& T_wrist_tool) {
  std::lock_guard lock(motion_mutex_);
  if (const auto busy = operations_.MotionOperation(); !busy.empty()) ThrowRobotBusy(busy);
  robot().SetTool(T_wrist_tool);
  return robot().ReadState();
}

}  // namespace cellsrv
