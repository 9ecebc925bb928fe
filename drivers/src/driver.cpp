#include "cellsrv/drivers/driver.h"

#include <string>

#include "cellsrv/drivers/robot_types.h"

namespace cellsrv {

std::string_view ReasonName(DriverErrorReason reason) {
  switch (reason) {
    case DriverErrorReason::kInvalidArgument:
      return "INVALID_ARGUMENT";
    case DriverErrorReason::kNotConfigured:
      return "NOT_CONFIGURED";
    case DriverErrorReason::kNotActive:
      return "NOT_ACTIVE";
    case DriverErrorReason::kInvalidTransition:
      return "INVALID_TRANSITION";
    case DriverErrorReason::kProtectiveStop:
      return "PROTECTIVE_STOP";
    case DriverErrorReason::kEmergencyStop:
      return "EMERGENCY_STOP";
    case DriverErrorReason::kLinkLost:
      return "LINK_LOST";
    case DriverErrorReason::kRobotMoving:
      return "ROBOT_MOVING";
    case DriverErrorReason::kOutOfReach:
      return "OUT_OF_REACH";
    case DriverErrorReason::kJointLimit:
      return "JOINT_LIMIT";
    case DriverErrorReason::kSingular:
      return "SINGULAR";
    case DriverErrorReason::kConfiguration:
      return "CONFIGURATION";
  }
  return "UNKNOWN";
}

std::string_view LifecycleName(Lifecycle state) {
  switch (state) {
    case Lifecycle::kUnconfigured:
      return "UNCONFIGURED";
    case Lifecycle::kInactive:
      return "INACTIVE";
    case Lifecycle::kActive:
      return "ACTIVE";
    case Lifecycle::kFault:
      return "FAULT";
  }
  return "UNKNOWN";
}

std::string_view RobotModeName(RobotMode mode) {
  switch (mode) {
    case RobotMode::kDisabled:
      return "DISABLED";
    case RobotMode::kIdle:
      return "IDLE";
    case RobotMode::kMoving:
      return "MOVING";
    case RobotMode::kJogging:
      return "JOGGING";
    case RobotMode::kStopping:
      return "STOPPING";
    case RobotMode::kProtectiveStop:
      return "PROTECTIVE_STOP";
    case RobotMode::kEmergencyStop:
      return "EMERGENCY_STOP";
  }
  return "UNKNOWN";
}

std::string_view MotionStatusName(MotionStatus status) {
  switch (status) {
    case MotionStatus::kNone:
      return "NONE";
    case MotionStatus::kRunning:
      return "RUNNING";
    case MotionStatus::kCompleted:
      return "COMPLETED";
    case MotionStatus::kStopped:
      return "STOPPED";
    case MotionStatus::kAborted:
      return "ABORTED";
  }
  return "UNKNOWN";
}

void LifecycleMachine::Transition(std::string_view name, Lifecycle from, Lifecycle to) {
  if (state_ != from) {
    throw DriverError(DriverErrorReason::kInvalidTransition,
                      std::string(name) + " of driver '" + driver_id_ + "' needs state " +
                          std::string(LifecycleName(from)) + ", but it is " +
                          std::string(LifecycleName(state_)));
  }
  state_ = to;
}

void LifecycleMachine::RequireConfigured() const {
  if (state_ == Lifecycle::kUnconfigured) {
    throw DriverError(DriverErrorReason::kNotConfigured,
                      "driver '" + driver_id_ + "' is UNCONFIGURED; call Configure() first");
  }
}

void LifecycleMachine::RequireActive(std::string_view what) const {
  RequireConfigured();
  if (state_ != Lifecycle::kActive) {
    std::string message = std::string(what) + " refused: driver '" + driver_id_ + "' is " +
                          std::string(LifecycleName(state_)) + ", needs ACTIVE";
    if (state_ == Lifecycle::kFault) message += " (fault: " + fault_reason_ + ")";
    throw DriverError(DriverErrorReason::kNotActive, message);
  }
}

}  // namespace cellsrv
