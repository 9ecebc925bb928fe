#pragma once

// The one exception type drivers throw. A caller (the server's API layer) maps `reason()` to a
// status and an UPPER_SNAKE ErrorInfo reason without parsing the message; the message carries
// the offending values for humans and logs.

#include <stdexcept>
#include <string>
#include <string_view>

namespace cellsrv {

/// Why a driver refused a request. Stable: the server maps each to a status code.
enum class DriverErrorReason {
  kInvalidArgument,    ///< Malformed request: non-finite numbers, speeds <= 0, empty path.
  kNotConfigured,      ///< Driver is UNCONFIGURED; reads and commands are unavailable.
  kNotActive,          ///< Motion needs the ACTIVE lifecycle state.
  kInvalidTransition,  ///< Lifecycle transition not allowed from the current state.
  kProtectiveStop,     ///< Robot is in a protective stop; ResetProtectiveStop() first.
  kEmergencyStop,      ///< Emergency stop engaged (or not yet reset).
  kLinkLost,           ///< The controller link is down; commands cannot reach it.
  kRobotMoving,        ///< Request needs the robot at rest.
  kOutOfReach,         ///< Target outside the arm's reach (no inverse kinematics solution).
  kJointLimit,         ///< Every solution (or the given joints) violates a joint limit.
  kSingular,           ///< Target or path at/near a singularity (joint speed would exceed limits).
  kConfiguration,      ///< Invalid driver configuration (TOML file, settings).
};

/// UPPER_SNAKE name of a reason ("OUT_OF_REACH"), as used in gRPC ErrorInfo.reason.
std::string_view ReasonName(DriverErrorReason reason);

/// Thrown by drivers for refused requests and invalid configuration. `joint_index()` names the
/// offending joint (0-based) for kJointLimit and kSingular, else -1.
class DriverError : public std::runtime_error {
 public:
  DriverError(DriverErrorReason reason, const std::string& message, int joint_index = -1)
      : std::runtime_error(message), reason_(reason), joint_index_(joint_index) {}

  DriverErrorReason reason() const { return reason_; }
  int joint_index() const { return joint_index_; }

 private:
  DriverErrorReason reason_;
  int joint_index_;
};

}  // namespace cellsrv
