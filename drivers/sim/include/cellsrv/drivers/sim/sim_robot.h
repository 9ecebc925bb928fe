#pragma once

// The mock cell's simulated arm: a Staubli TX60 (kinematics.h) whose controller knows only the
// NOMINAL kinematics while the physical arm follows the TRUE kinematics (nominal plus seeded
// errors). Every pose the Robot interface reports is nominal forward kinematics of the encoder
// joints; where the flange and the tool tip physically are is ground truth, available only
// through Truth() (for sensor simulation, tests and evaluation; the server's algorithms must
// never use it).
//
// Simulated effects, per 4 ms controller cycle:
// - trajectory generation (trajectory.h): synchronised trapezoidal joint moves, straight TCP
//   lines, blended continuous paths, hold-to-run jog limited to 250 mm/s at the TCP;
// - servo lag: the encoder joints follow the setpoint through a first-order lag
//   (ServoSettings::lag_s), so the TCP trails the commanded point by about speed * lag;
// - a lightly damped vibration mode per joint, excited by joint acceleration, between the
//   encoder (motor side) and the link, so the physical arm rings after starts and stops while
//   the encoder does not see it: a motion is kCompleted once the encoders are in position, and
//   the arm comes to rest within settle_time() after that;
// - repeatability: each time the arm comes to rest it lands with a fresh seeded link-side joint
//   offset (backlash, friction) sized to give the configured ISO 9283 RP at the flange; the
//   encoder repeats exactly, the physical flange scatters;
// - kinematic errors: DH parameter errors and gear compliance under gravity (J2, J3);
// - a position latch: FireTrigger() (the hardware input) latches the encoder joints and their
//   nominal poses with a sequence number; the latched poses travel to the PC over a link with
//   latency (0.2-0.3 s), random and injected spikes (1 s), FIFO order, no loss;
// - a stop-and-look read that costs 0.5 s;
// - faults on demand: protective stop, latency spike, link loss, e-stop.
//
// Determinism: all randomness comes from seeded Rng streams derived from `settings.seed`; the
// same seed and the same commands at the same cycles give identical states and latches.
//
// Threading: SimRobot is stepped by a SimClock (it registers itself in the constructor and
// unregisters in the destructor; destroy it only while nobody steps the clock). Every public
// method is safe to call from any thread; one internal mutex serialises them with Step().
// Blocking calls (WaitMotionDone, ReadStoppedPose) wait on the SimClock and never hold the mutex
// while waiting: in stepped mode the calling thread steps the simulation itself.

#include <array>
#include <cstdint>
#include <deque>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include <Eigen/Geometry>

#include "cellsrv/drivers/robot.h"
#include "cellsrv/drivers/sim/kinematics.h"
#include "cellsrv/drivers/sim/rng.h"
#include "cellsrv/drivers/sim/sim_clock.h"
#include "cellsrv/drivers/units.h"

namespace cellsrv::sim {

namespace internal {
class PathFollower;
class CartesianPath;
struct ScalingLimits;
}  // namespace internal

/// Differences between the true and the nominal arm. Zero everywhere makes them identical.
struct KinematicErrorSettings {
  /// Standard deviation of the error of every DH length (a and d of each joint) [mm].
  double link_length_sigma_mm = 0.14;
  /// Standard deviation of the error of every DH twist (alpha) [rad].
  double twist_sigma_rad = DegToRad(0.0135);
  /// Standard deviation of the zero offset of every joint [rad].
  double joint_zero_sigma_rad = DegToRad(0.0135);
  /// Gear compliance under gravity [rad per N m] per joint; only J2 and J3 carry gravity torque
  /// in this model, other entries must be 0.
  JointVector compliance_rad_per_nm = (JointVector() << 0, 2.5e-6, 4e-6, 0, 0, 0).finished();
  /// Masses for the gravity torques: upper arm (at mid J2-J3), forearm (at mid J3-wrist centre),
  /// payload (at the flange) [kg].
  double upper_arm_mass_kg = 8.0;
  double forearm_mass_kg = 5.0;
  double payload_mass_kg = 2.0;
};

struct RepeatabilitySettings {
  /// ISO 9283 pose repeatability RP at the flange [mm]: the link-side offset drawn at each
  /// settle is an isotropic Gaussian flange displacement of sigma = RP / 3.62 (for a 3-D
  /// Gaussian, mean + 3 std of the distance is 3.62 sigma), mapped to the joints through the
  /// Jacobian. 0 disables it.
  double rp_mm = 0.02;
  /// Time constant with which the arm settles into the new offset after coming to rest [s].
  double settle_time_constant_s = 0.03;
};

struct ServoSettings {
  /// First-order lag of the encoder joints behind the setpoint [s]. Must be >= 0.
  double lag_s = 0.008;
  /// Vibration mode between motor and link, per joint: natural frequency [Hz], damping ratio,
  /// and the link deflection per unit of motor acceleration relative to the rigid-body value
  /// 1/omega^2 (0 disables the mode).
  double vibration_frequency_hz = 12.0;
  double vibration_damping_ratio = 0.08;
  double vibration_gain = 0.3;
};

struct LatchLinkSettings {
  /// Latency of each latched pose drawn uniformly in [min, max] [s] (this is the jitter).
  double min_latency_s = 0.2;
  double max_latency_s = 0.3;
  /// Probability that a latched pose is delayed by a spike, and the spike's latency [s].
  double spike_probability = 0.002;
  double spike_latency_s = 1.0;
};

struct JogSettings {
  /// TCP speed limit of manual motion [mm/s] (ISO 10218 reduced speed: 250 mm/s).
  double max_tcp_speed_mm_per_s = 250.0;
  double max_angular_speed_rad_per_s = DegToRad(30.0);
  /// Joint jog speed limit as a fraction of each joint's maximum speed.
  double joint_speed_fraction = 0.1;
  double accel_mm_per_s2 = 1000.0;
  double angular_accel_rad_per_s2 = DegToRad(120.0);
  /// Joint jog acceleration as a fraction of each joint's maximum acceleration.
  double joint_accel_fraction = 0.25;
};

struct SimRobotSettings {
  std::string id = "robot";
  /// Seed of every random process of the arm (kinematic errors, repeatability, link latency);
  /// the mock cell's default seed.
  std::uint64_t seed = 28;
  /// Joints at start [rad]; within limits.
  JointVector initial_joints =
      (JointVector() << 0.0, 0.0, DegToRad(90.0), 0.0, DegToRad(90.0), 0.0).finished();
  /// The tool physically mounted on the flange (ground truth; the controller's tool is whatever
  /// SetTool() selects, identity at start).
  Pose physical_T_wrist_tool;
  KinematicErrorSettings kinematic_errors;
  RepeatabilitySettings repeatability;
  ServoSettings servo;
  LatchLinkSettings latch_link;
  JogSettings jog;
  /// Cost of a stop-and-look read [s].
  double stop_and_look_s = 0.5;
  /// Category 2 stop deceleration along Cartesian paths [mm/s^2] and [rad/s^2]; joint moves
  /// stop at the joints' maximum acceleration.
  double stop_decel_mm_per_s2 = 2000.0;
  double stop_decel_rad_per_s2 = DegToRad(600.0);
  /// Upper bound for CartesianMotion speeds [mm/s].
  double max_tcp_speed_mm_per_s = 2000.0;

  /// Throws DriverError(kConfiguration) naming the first invalid field.
  void Validate() const;
};

class SimRobot final : public Robot, public SimDevice {
 public:
  /// Draws the true kinematics from the seed and registers with `clock` (which must outlive
  /// this object). Starts UNCONFIGURED, at rest at `settings.initial_joints`. Throws
  /// DriverError(kConfiguration) for invalid settings.
  SimRobot(const SimRobotSettings& settings, SimClock& clock);
  ~SimRobot() override;

  // Driver.
  Lifecycle state() const override;
  std::string fault_reason() const override;
  void Configure() override;
  void Activate() override;
  void Deactivate() override;
  void Reset() override;

  // Robot.
  const JointLimits& limits() const override { return nominal_.limits(); }
  /// Derived from the settings, so it stays true when they change. The vibration mode rings
  /// down as exp(-zeta omega t). Each step da in a joint's acceleration starts a free
  /// oscillation of at most gain da / (omega^2 sqrt(1 - zeta^2)) rad; the controller's
  /// trapezoidal time scaling steps it four times by at most the joint's rated acceleration a_j
  /// (smooth changes along curved paths excite less); and a joint deflection moves the flange
  /// or the physical tool tip by at most lever_j per rad (the DH lengths beyond the joint's axis
  /// plus the tool's offset from the flange). So a motion within the rated accelerations ends
  /// with at most A = 4 gain / (omega^2 sqrt(1 - zeta^2)) * sum_j a_j lever_j of ringing, which
  /// decays below 9 um after ln(A / 9 um) / (zeta omega). The repeatability offset settles with
  /// its time constant from at most 2.76 RP (two 5-sigma draws apart) to 1 um. settle_time() is
  /// the longer of the two, rounded up to whole controller cycles: with the mock cell's
  /// defaults (a 150 mm tool) A = 24 mm and 1.31 s. The bound is conservative: after ordinary
  /// moves the ringing is a few tenths of a millimetre and under 0.01 mm within about 0.6 s
  /// (test_sim_motion measures it).
  CellDuration settle_time() const override { return settle_time_; }
  RobotState ReadState() const override;
  std::vector<RobotState> ReadStatesSince(std::uint64_t after_sequence) const override;
  ReachabilityResult CheckReachable(const Pose& T_base_tool) const override;
  ReachabilityResult CheckJoints(const JointVector& joints) const override;
  std::vector<JointVector> InverseKinematics(const Pose& T_base_tool) const override;
  std::uint64_t MoveJoints(const JointVector& target, const JointMotion& motion) override;
  std::uint64_t MoveJointsToPose(const Pose& T_base_tool, const JointMotion& motion) override;
  std::uint64_t MoveLinear(const Pose& T_base_tool, const CartesianMotion& motion) override;
  std::uint64_t MovePath(std::span<const Pose> T_base_tool, const PathMotion& motion) override;
  ReachabilityResult CheckPath(const JointVector& start, std::span<const Pose> T_base_tool,
                               const PathMotion& motion) const override;
  void Jog(const JogCommand& command) override;
  void Stop() override;
  void ResetProtectiveStop() override;
  void SetTool(const Pose& T_wrist_tool) override;
  Pose tool() const override;
  bool WaitMotionDone(CellDuration timeout) override;
  RobotState ReadStoppedPose() override;
  std::vector<LatchedPose> ReadLatchedPoses() override;

  // SimDevice: one 4 ms controller cycle. Called by the SimClock only.
  void Step(CellTime now) override;

  // --- Simulation-only inputs and fault injection (mock cell; not part of Robot). ---

  /// The latch trigger input, software side: latches the current cycle's encoder joints and
  /// their nominal poses under the next number of the robot's own counter (1, 2, ...), which it
  /// returns. Works in every lifecycle state (it is hardware).
  std::uint64_t FireTrigger();
  /// The latch trigger input wired to another device (the scanner's trigger output): latches the
  /// encoder joints at `time` (linearly interpolated between the last two controller cycles, as
  /// a hardware latch capturing the encoder counts at the pulse edge) under the trigger's own
  /// `sequence`. `time` must lie within the last cycle, [now - 4 ms, now]; earlier or later
  /// times are clamped to it. Callable from the clock's stepping thread (a device's Step; register
  /// that device after the robot, so the robot has already stepped to the cycle) or any other
  /// thread. Do not mix with FireTrigger() on one robot (the numbers would interleave).
  void LatchAt(std::uint64_t sequence, CellTime time);
  /// Protective stop from the safety system: category 2 ramp to rest, then motion is refused
  /// until ResetProtectiveStop().
  void TriggerProtectiveStop(const std::string& reason);
  /// Every pose latched during the next `window` arrives with at least `latency`.
  void InjectLatencySpike(CellDuration latency, CellDuration window);
  /// Takes the PC-controller link down or up. While down: ReadState() returns the last state
  /// received (faults.link_lost), commands throw kLinkLost, latched poses queue in the
  /// controller and arrive once the link is back. Stop() still acts (hard-wired safety).
  void SetLinkLost(bool lost);
  /// E-stop (category 0): power off, brakes hold the encoder joints at once; lifecycle FAULT.
  void PressEmergencyStop();
  /// Releases the e-stop button; the driver stays in FAULT until Reset().
  void ReleaseEmergencyStop();
  /// A tool crash: the physically mounted tool becomes `T_wrist_tool` (finite, unit quaternion;
  /// kInvalidArgument otherwise). The controller's tool (SetTool) is unchanged: the server must
  /// notice by re-checking its calibration.
  void CrashTool(const Pose& T_wrist_tool);

  /// Ground truth of the physical arm. Never used by the server's algorithms.
  class GroundTruth {
   public:
    /// Physical flange pose now (true kinematics of the link-side joints: encoder + vibration +
    /// settle offset + gear compliance).
    Pose T_base_wrist() const;
    /// Physical tool tip now: true flange times the physically mounted tool.
    Pose T_base_tool() const;
    /// Link-side joints now [rad] (before gear compliance).
    JointVector link_joints() const;
    /// True flange pose of a static arm at encoder joints `q` (kinematic errors and gear
    /// compliance only; no vibration, no settle offset).
    Pose TrueForwardKinematics(const JointVector& q) const;
    const DhTable& true_dh() const { return robot_.true_dh_; }
    /// The physically mounted tool: settings.physical_T_wrist_tool until CrashTool() bends it.
    Pose physical_T_wrist_tool() const;

   private:
    friend class SimRobot;
    explicit GroundTruth(const SimRobot& robot) : robot_(robot) {}
    const SimRobot& robot_;
  };
  GroundTruth Truth() const { return GroundTruth(*this); }

  /// The nominal kinematics the controller uses (also what a calibrated server would know).
  const ArmKinematics& nominal_kinematics() const { return nominal_; }
  const SimRobotSettings& settings() const { return settings_; }
  SimClock& clock() const { return clock_; }

 private:
  struct JogState {
    bool active = false;
    JogFrame frame = JogFrame::kBase;
    Twist target = Twist::Zero();   // already scaled to the limits
    Twist current = Twist::Zero();  // joint velocities or TCP twist in the jog frame
    CellTime expires{};
  };

  // All private methods expect mutex_ held.
  void RequireMotionAllowed(const char* what) const;
  bool AtRest() const;
  bool InPosition() const;
  std::uint64_t MoveJointsLocked(const JointVector& target, const JointMotion& motion);
  internal::ScalingLimits CartesianLimits(const internal::CartesianPath& path,
                                          const CartesianMotion& motion) const;
  void ProtectiveStopLocked(const std::string& reason);
  JointVector GravityDeflection(const JointVector& q) const;
  Eigen::Isometry3d TrueFlange(const JointVector& encoder, const JointVector& link_offset) const;
  JointVector DrawSettleOffset(const JointVector& q);
  std::uint64_t StartMotion(std::deque<std::unique_ptr<internal::PathFollower>> followers);
  std::unique_ptr<internal::PathFollower> PlanLine(const Eigen::Isometry3d& T_start,
                                                   const Eigen::Isometry3d& T_end,
                                                   const CartesianMotion& motion,
                                                   const JointVector& q_start,
                                                   JointVector* q_end) const;
  // MovePath's argument checks (DriverError kInvalidArgument), `what` naming the caller.
  void CheckPathArguments(std::span<const Pose> T_base_tool, const PathMotion& motion,
                          const char* what) const;
  // MovePath's plan from `q_start` (validated: DriverError with the reason otherwise).
  std::deque<std::unique_ptr<internal::PathFollower>> PlanPath(const JointVector& q_start,
                                                               std::span<const Pose> T_base_tool,
                                                               const PathMotion& motion) const;
  void StopMotion(MotionStatus status);
  void StepTrajectory(double dt);
  void StepJog(double dt);
  void AbortJog();
  void UpdateState(CellTime now);
  RobotMode CurrentMode() const;
  void RefreshMode();
  void DeliverLatches(CellTime now);
  void Latch(LatchedPose pose);
  Eigen::Isometry3d ToolOf(const JointVector& q) const;

  const SimRobotSettings settings_;
  SimClock& clock_;
  // The physically mounted tool (guarded by mutex_): the settings' until CrashTool.
  Pose physical_tool_;
  const ArmKinematics nominal_;
  const CellDuration settle_time_;
  DhTable true_dh_;
  Rng settle_rng_;
  Rng latch_rng_;

  mutable std::mutex mutex_;
  LifecycleMachine lifecycle_;
  Eigen::Isometry3d T_wrist_tool_ = Eigen::Isometry3d::Identity();

  // Controller.
  std::uint64_t sequence_ = 0;
  CellTime time_{};
  JointVector q_cmd_;
  JointVector q_enc_;
  JointVector q_enc_prev_;
  JointVector q_enc_prev2_;
  std::deque<std::unique_ptr<internal::PathFollower>> followers_;
  JogState jog_;
  bool stopping_ = false;  // a Stop()/protective ramp is in progress
  bool protective_stop_ = false;
  std::string protective_stop_reason_;
  bool estop_engaged_ = false;  // fault not yet reset
  bool estop_pressed_ = false;  // button still down
  bool link_lost_ = false;
  bool was_at_rest_ = true;
  std::uint64_t motion_id_ = 0;
  MotionStatus motion_status_ = MotionStatus::kNone;
  MotionStatus pending_status_ = MotionStatus::kCompleted;  // status once at rest

  // Physical (link side).
  JointVector vibration_;       // link deflection [rad]
  JointVector vibration_rate_;  // [rad/s]
  JointVector settle_offset_;   // current link-side offset [rad]
  JointVector settle_target_;   // offset drawn at the last settle [rad]

  // Reported state.
  RobotState state_;
  RobotState received_state_;       // what the PC last received (differs while the link is down)
  std::deque<RobotState> history_;  // the last kStateHistoryCycles received cycle states
  Eigen::Vector3d previous_tcp_;

  // Latch link.
  std::uint64_t latch_sequence_ = 0;
  struct InFlight {
    LatchedPose pose;
    CellTime arrival;
  };
  std::deque<InFlight> in_flight_;
  std::vector<LatchedPose> arrived_;
  CellTime last_arrival_{};
  CellTime spike_until_{};
  CellDuration spike_latency_{};
};

}  // namespace cellsrv::sim
