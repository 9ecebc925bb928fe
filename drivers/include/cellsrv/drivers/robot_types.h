#pragma once

// The robot vocabulary: joint vectors, the state the controller reports every cycle, latched
// poses, motion and jog requests, reachability answers. Plain C++ and Eigen (no gRPC/protobuf).
//
// Units: millimetres, radians, seconds (durations as CellDuration). Frames: `base` (robot base),
// `wrist` (the flange), `tool` (the active tool's centre point, TCP). `T_a_b` is the pose of b
// in a. Every pose a Robot reports is computed by the controller from the encoder joints with
// its NOMINAL kinematics; on an inaccurate arm the physical flange is elsewhere by the absolute
// accuracy error (about 0.5 mm), which is why the method teaches paths with a sensor.

#include <cstdint>
#include <string>
#include <string_view>

#include <Eigen/Core>

#include "cellsrv/drivers/cell_time.h"
#include "cellsrv/drivers/errors.h"
#include "cellsrv/drivers/pose.h"

namespace cellsrv {

inline constexpr int kNumJoints = 6;
/// Joint positions [rad] (or velocities [rad/s]), joint 1 (base) first.
using JointVector = Eigen::Matrix<double, kNumJoints, 1>;
/// A Cartesian twist at a point: [vx, vy, vz] in mm/s, then [wx, wy, wz] in rad/s.
using Twist = Eigen::Matrix<double, 6, 1>;

/// What the controller is doing.
enum class RobotMode {
  kDisabled,        ///< Not ACTIVE (servo off, brakes on): lifecycle INACTIVE/UNCONFIGURED.
  kIdle,            ///< At rest, accepting motion.
  kMoving,          ///< Executing MoveJoints/MoveLinear/MovePath.
  kJogging,         ///< Following Jog commands.
  kStopping,        ///< Ramping down after Stop() (category 2: stays powered, on path).
  kProtectiveStop,  ///< Stopped by the safety system; motion refused until ResetProtectiveStop().
  kEmergencyStop,   ///< E-stop: power removed (category 0); lifecycle FAULT until Reset().
};

/// How the most recent motion (identified by `RobotState::motion_id`) ended.
///
/// The status follows the controller, which sees the motors' encoders, not the arm's structure:
/// kCompleted means the trajectory ended and the encoders are in position at its target (the
/// servo holds them there), while the physical arm (gears and links) may still ring and settle
/// for up to Robot::settle_time(). A procedure that needs the arm itself at rest (a measurement
/// with the arm stopped, a camera image of the tool) waits that long after kCompleted.
enum class MotionStatus {
  kNone,     ///< No motion commanded yet.
  kRunning,  ///< Executing: the trajectory is not finished or the encoders not yet in position.
  /// The trajectory ended and the encoders are in position at the target; the structure may
  /// still ring for up to Robot::settle_time().
  kCompleted,
  /// Halted by Stop() or Deactivate(); the encoders at rest, the structure settling as after
  /// kCompleted.
  kStopped,
  kAborted,  ///< Halted by a protective stop, an e-stop or a jog reaching a limit.
};

/// Active fault conditions. Several may be set at once.
struct RobotFaults {
  bool protective_stop = false;
  bool emergency_stop = false;
  /// The PC-controller link is down: the state is stale and commands are refused.
  bool link_lost = false;

  bool any() const { return protective_stop || emergency_stop || link_lost; }
  friend bool operator==(const RobotFaults&, const RobotFaults&) = default;
};

/// One controller cycle's report.
struct RobotState {
  /// Controller cycle counter: +1 every cycle (4 ms on the simulated arm), so a gap in the
  /// sequence means a missed cycle.
  std::uint64_t sequence = 0;
  CellTime time{};
  /// Encoder joint positions [rad].
  JointVector joints = JointVector::Zero();
  /// Setpoint the trajectory generator sent to the servos this cycle [rad]; `joints` lags it.
  JointVector commanded_joints = JointVector::Zero();
  /// Nominal forward kinematics of `joints`: flange in base.
  Pose T_base_wrist;
  /// T_base_wrist * active tool (SetTool).
  Pose T_base_tool;
  /// Speed of the TCP of `T_base_tool` over the last cycle [mm/s].
  double tcp_speed_mm_per_s = 0.0;
  RobotMode mode = RobotMode::kDisabled;
  RobotFaults faults;
  /// Id of the most recent accepted motion (Move*, or a jog session), 0 before the first one.
  std::uint64_t motion_id = 0;
  MotionStatus motion_status = MotionStatus::kNone;

  friend bool operator==(const RobotState&, const RobotState&) = default;
};

/// A pose latched by the position-latch trigger input, read later from the latch buffer.
struct LatchedPose {
  /// 1 for the first trigger after the driver was created, +1 per trigger, never reused.
  std::uint64_t sequence = 0;
  /// Controller time of the cycle the trigger was sampled in.
  CellTime time{};
  /// Encoder joints at the trigger, and their nominal forward kinematics.
  JointVector joints = JointVector::Zero();
  Pose T_base_wrist;
  Pose T_base_tool;

  friend bool operator==(const LatchedPose&, const LatchedPose&) = default;
};

/// Point-to-point motion: all joints start and stop together (synchronised trapezoidal profile).
struct JointMotion {
  double speed_fraction = 0.25;  ///< (0, 1] of each joint's maximum speed.
  double accel_fraction = 0.5;   ///< (0, 1] of each joint's maximum acceleration.
};

/// Straight-line motion of the TCP with orientation interpolated (slerp) along it. The slower of
/// the linear and angular limits governs, so both finish together.
struct CartesianMotion {
  double speed_mm_per_s = 50.0;
  double accel_mm_per_s2 = 500.0;
  double angular_speed_rad_per_s = 0.5;
  double angular_accel_rad_per_s2 = 5.0;
};

/// A sequence of TCP poses.
struct PathMotion {
  CartesianMotion motion;
  /// false: a straight line to each pose, stopping (in position) at each.
  /// true: continuous motion at constant speed; each corner is replaced by a smooth curve that
  /// starts and ends `blend_radius_mm` before and after the via point (less where a segment is
  /// shorter than twice that), so the TCP passes near, not through, the via points. The first
  /// and last poses are reached exactly.
  bool blended = false;
  double blend_radius_mm = 5.0;
};

enum class JogFrame {
  kJoint,  ///< `velocity` holds six joint speeds [rad/s].
  kBase,   ///< `velocity` is a TCP twist with axes of the base frame.
  kTool,   ///< `velocity` is a TCP twist with axes of the tool frame.
};

/// Hold-to-run manual motion (teach pendant): the robot follows `velocity` for `hold` after the
/// command arrives and ramps to rest unless another Jog() refreshes it. The TCP speed is limited
/// to the controller's jog limit (250 mm/s on the simulated arm) by scaling the request down;
/// angular speed and joint speeds are capped likewise. A jog that reaches a joint limit or would
/// pass near a singularity halts (status kAborted).
struct JogCommand {
  JogFrame frame = JogFrame::kBase;
  Twist velocity = Twist::Zero();
  CellDuration hold = std::chrono::milliseconds(200);  ///< In (0, 5] s.
};

/// Answer to a reachability (inverse kinematics) query.
struct ReachabilityResult {
  bool reachable = false;
  /// Why not; meaningful only when !reachable.
  DriverErrorReason reason = DriverErrorReason::kOutOfReach;
  /// Human-readable reason with the offending values; empty when reachable.
  std::string message;
  /// For kJointLimit: the joint that is out of range (0-based), else -1.
  int joint_index = -1;
  /// When reachable: the solution the robot would use (the configuration nearest to the current
  /// joints), in rad.
  JointVector joints = JointVector::Zero();

  /// Throws DriverError(reason, message, joint_index) unless reachable.
  void ThrowIfUnreachable() const {
    if (!reachable) throw DriverError(reason, message, joint_index);
  }
};

/// Published limits of the arm.
struct JointLimits {
  JointVector lower_rad = JointVector::Zero();
  JointVector upper_rad = JointVector::Zero();
  JointVector max_speed_rad_per_s = JointVector::Zero();
  JointVector max_accel_rad_per_s2 = JointVector::Zero();
};

std::string_view RobotModeName(RobotMode mode);
std::string_view MotionStatusName(MotionStatus status);

}  // namespace cellsrv
