#include "cellsrv/api/convert_robot.h"

#include "cellsrv/api/convert_geometry.h"

namespace cellsrv::api {

namespace {

cell::v1::RobotMode ToProto(RobotMode mode) {
  switch (mode) {
    case RobotMode::kDisabled:
      return cell::v1::ROBOT_MODE_DISABLED;
    case RobotMode::kIdle:
      return cell::v1::ROBOT_MODE_IDLE;
    case RobotMode::kMoving:
      return cell::v1::ROBOT_MODE_MOVING;
    case RobotMode::kJogging:
      return cell::v1::ROBOT_MODE_JOGGING;
    case RobotMode::kStopping:
      return cell::v1::ROBOT_MODE_STOPPING;
    case RobotMode::kProtectiveStop:
      return cell::v1::ROBOT_MODE_PROTECTIVE_STOP;
    case RobotMode::kEmergencyStop:
      return cell::v1::ROBOT_MODE_EMERGENCY_STOP;
  }
  return cell::v1::ROBOT_MODE_UNSPECIFIED;
}

cell::v1::MotionStatus ToProto(MotionStatus status) {
  switch (status) {
    case MotionStatus::kNone:
      return cell::v1::MOTION_STATUS_NONE;
    case MotionStatus::kRunning:
      return cell::v1::MOTION_STATUS_RUNNING;
    case MotionStatus::kCompleted:
      return cell::v1::MOTION_STATUS_COMPLETED;
    case MotionStatus::kStopped:
      return cell::v1::MOTION_STATUS_STOPPED;
    case MotionStatus::kAborted:
      return cell::v1::MOTION_STATUS_ABORTED;
  }
  return cell::v1::MOTION_STATUS_UNSPECIFIED;
}

}  // namespace

cell::v1::RobotState ToProto(const RobotState& state) {
  cell::v1::RobotState out;
  out.set_sequence(state.sequence);
  *out.mutable_cell_time() = ToProtoDuration(state.time);
  JointsToDegrees(state.joints, out.mutable_joint_positions_deg());
  JointsToDegrees(state.commanded_joints, out.mutable_commanded_joint_positions_deg());
  *out.mutable_base_wrist_pose() = ToProto(state.T_base_wrist);
  *out.mutable_base_tool_pose() = ToProto(state.T_base_tool);
  out.set_tcp_speed_mm_per_s(state.tcp_speed_mm_per_s);
  out.set_mode(ToProto(state.mode));
  out.mutable_faults()->set_protective_stop(state.faults.protective_stop);
  out.mutable_faults()->set_emergency_stop(state.faults.emergency_stop);
  out.mutable_faults()->set_link_lost(state.faults.link_lost);
  out.set_motion_id(state.motion_id);
  out.set_motion_status(ToProto(state.motion_status));
  return out;
}

cell::v1::LatchedPose ToProto(const LatchedPose& pose) {
  cell::v1::LatchedPose out;
  out.set_sequence(pose.sequence);
  *out.mutable_cell_time() = ToProtoDuration(pose.time);
  JointsToDegrees(pose.joints, out.mutable_joint_positions_deg());
  *out.mutable_base_wrist_pose() = ToProto(pose.T_base_wrist);
  *out.mutable_base_tool_pose() = ToProto(pose.T_base_tool);
  return out;
}

}  // namespace cellsrv::api
