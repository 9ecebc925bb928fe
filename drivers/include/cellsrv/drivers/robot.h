#pragma once

// The robot interface: what the server's procedures may ask of an arm. A real driver (the
// controller's own protocol) and the mock cell's simulated arm (drivers/sim) both implement it.
//
// Contract shared by every method:
// - Units and frames as in robot_types.h (mm, rad, `T_a_b`). Cartesian targets are TCP poses
//   T_base_tool of the ACTIVE tool (SetTool); use an identity tool to command the flange.
// - Reads (ReadState, ReadLatchedPoses, queries) need a configured driver (else
//   DriverError(kNotConfigured)). Motion (Move*, Jog) needs lifecycle ACTIVE, no protective stop,
//   no e-stop and an up link; otherwise it throws DriverError with kNotActive, kProtectiveStop,
//   kEmergencyStop or kLinkLost and nothing moves.
// - Move* validate the whole motion before it starts (reach, joint limits, singularities along
//   Cartesian paths, argument ranges) and throw DriverError with the reason and the offending
//   values; nothing moves then. A motion that was accepted starts executing. Move* and SetTool
//   need the robot at rest (kRobotMoving otherwise: Stop() and WaitMotionDone() first).
// - Move* return immediately with the motion's id; progress shows in ReadState() (mode,
//   motion_id, motion_status) and WaitMotionDone() blocks until the robot is at rest.
// - Stop() is always allowed, in any state, and never throws.
//
// Threading: every method is safe to call from any thread. Blocking calls (WaitMotionDone,
// ReadStoppedPose) wait on the cell Clock, so on a simulated cell they take simulated time.

#include <cstdint>
#include <span>
#include <vector>

#include "cellsrv/drivers/driver.h"
#include "cellsrv/drivers/robot_types.h"

namespace cellsrv {

class Robot : public Driver {
 public:
  using Driver::Driver;

  virtual const JointLimits& limits() const = 0;

  /// The time after a motion ends in position (MotionStatus::kCompleted, or kStopped by a
  /// controlled stop) within which the physical arm comes to rest within 0.01 mm of its final
  /// pose, at the flange and at the mounted tool's tip: the encoders are in position at once,
  /// the structure still rings and settles. Holds for motions within the arm's rated joint
  /// accelerations (limits().max_accel_rad_per_s2); not after an e-stop. A real driver takes
  /// it from its configuration (the arm's pose stabilisation time, ISO 9283, for the tool it
  /// carries). Constant for the driver's lifetime and, like limits(), available in every
  /// lifecycle state.
  virtual CellDuration settle_time() const = 0;

  /// The latest controller cycle's state. While the link is down it is the last state received,
  /// with faults.link_lost set.
  virtual RobotState ReadState() const = 0;

  /// How many controller cycles ReadStatesSince() can return at least (30 s at 250 Hz).
  static constexpr std::size_t kStateHistoryCycles = 7500;
  /// Every cycle's state received since `after_sequence` (exclusive), oldest first: the states of
  /// up to the last kStateHistoryCycles cycles. A caller that reads at least that often sees every
  /// cycle; a gap in the sequence numbers means it fell further behind (or the link was down).
  virtual std::vector<RobotState> ReadStatesSince(std::uint64_t after_sequence) const = 0;

  /// Inverse kinematics of a TCP pose with the active tool: reachable, and the solution nearest to
  /// the current joints that respects the joint limits; otherwise the reason (kOutOfReach,
  /// kJointLimit with the joint and its values). Near-singular targets are reachable (a PTP move
  /// can go there); singularities matter for Cartesian paths, which Move* check.
  virtual ReachabilityResult CheckReachable(const Pose& T_base_tool) const = 0;
  /// Whether `joints` are within the limits (kJointLimit with the joint otherwise, kInvalidArgument
  /// for non-finite values).
  virtual ReachabilityResult CheckJoints(const JointVector& joints) const = 0;
  /// Every inverse kinematics solution of a TCP pose that respects the joint limits (up to 8
  /// configurations; for wrist joints with more than 360 deg of range, the turn nearest to the
  /// current joints). Empty if none.
  virtual std::vector<JointVector> InverseKinematics(const Pose& T_base_tool) const = 0;

  /// Point-to-point motion in joint space to `target` [rad].
  virtual std::uint64_t MoveJoints(const JointVector& target, const JointMotion& motion) = 0;
  /// Point-to-point motion in joint space to a TCP pose (configuration nearest to the current).
  virtual std::uint64_t MoveJointsToPose(const Pose& T_base_tool, const JointMotion& motion) = 0;
  /// Straight-line TCP motion to `T_base_tool`.
  virtual std::uint64_t MoveLinear(const Pose& T_base_tool, const CartesianMotion& motion) = 0;
  /// Motion through `T_base_tool` in order, starting from the current pose (PathMotion says how).
  virtual std::uint64_t MovePath(std::span<const Pose> T_base_tool, const PathMotion& motion) = 0;
  /// MovePath's validation without moving: the path through `T_base_tool` (active tool) as it
  /// would run with the robot at rest at the joints `start` [rad]. Reachable, or the reason
  /// (kOutOfReach, kJointLimit, kSingular, kInvalidArgument, ...) with the offending values and
  /// the pose's index in the message. Lets a procedure check a whole motion (the path from where
  /// an approach will leave the robot) before its first move.
  virtual ReachabilityResult CheckPath(const JointVector& start, std::span<const Pose> T_base_tool,
                                       const PathMotion& motion) const = 0;
  /// Hold-to-run manual motion (see JogCommand). Refreshing a jog keeps its motion id; a jog may
  /// start only at rest or while jogging.
  virtual void Jog(const JogCommand& command) = 0;

  /// Controlled stop, category 2: decelerates along the current path to rest, stays powered.
  virtual void Stop() = 0;
  /// Leaves a protective stop. Throws kRobotMoving until the robot is at rest, kInvalidTransition
  /// when there is no protective stop.
  virtual void ResetProtectiveStop() = 0;

  /// Selects the active tool transform (TCP in the flange frame). Throws kRobotMoving while
  /// moving, kInvalidArgument for a non-finite pose.
  virtual void SetTool(const Pose& T_wrist_tool) = 0;
  virtual Pose tool() const = 0;

  /// Blocks until the robot is at rest (motion done, in position, or stopped by a fault) and
  /// returns true, or returns false after `timeout`.
  virtual bool WaitMotionDone(CellDuration timeout) = 0;

  /// Stop-and-look: asks the controller for the pose of the stopped robot over the slow request
  /// channel (about 0.5 s on the simulated arm, as in the paper). Throws kRobotMoving if the
  /// robot is moving, kLinkLost if the link is down.
  virtual RobotState ReadStoppedPose() = 0;

  /// Drains the PC-side latch buffer: every latched pose that has arrived over the link since the
  /// last call, in trigger order. Latched poses arrive late (0.2 to 1 s) but are never lost or
  /// reordered; while the link is down none arrive, and they follow once it is back.
  virtual std::vector<LatchedPose> ReadLatchedPoses() = 0;
};

}  // namespace cellsrv
