#include "cellsrv/drivers/sim/sim_robot.h"

#include <algorithm>
#include <cmath>
#include <utility>

#include <fmt/format.h>

#include "cellsrv/drivers/units.h"
#include "trajectory.h"

namespace cellsrv::sim {
namespace {

using internal::CartesianPath;
using internal::JointLinePath;
using internal::PathFollower;
using internal::ScalingLimits;

constexpr double kGravity = 9.81;  // [m/s^2]
// Encoder within this of the setpoint counts as in position; the servo then holds it exactly.
constexpr double kInPositionRad = 1e-9;
// For a 3-D isotropic Gaussian of sigma 1 the distance to the centre has mean 1.596 and standard
// deviation 0.674, so ISO 9283 RP = mean + 3 std = 3.62 sigma.
constexpr double kRpPerSigma = 3.62;
constexpr int kVibrationSubsteps = 8;

const double kCycleS = ToSeconds(SimClock::kCycle);

void Check(bool ok, const std::string& what) {
  if (!ok) throw DriverError(DriverErrorReason::kConfiguration, "SimRobotSettings: " + what);
}

bool IsFinitePose(const Pose& pose) {
  return pose.position_mm.allFinite() && pose.orientation.coeffs().allFinite() &&
         pose.orientation.norm() > 0.5;
}

void CheckArgument(bool ok, const std::string& message) {
  if (!ok) throw DriverError(DriverErrorReason::kInvalidArgument, message);
}

void CheckCartesianMotion(const CartesianMotion& m, double max_speed, const char* what) {
  const auto positive = [](double x) { return std::isfinite(x) && x > 0.0; };
  CheckArgument(positive(m.speed_mm_per_s) && m.speed_mm_per_s <= max_speed,
                fmt::format("{}: speed_mm_per_s must be in (0, {}], got {}", what, max_speed,
                            m.speed_mm_per_s));
  CheckArgument(positive(m.accel_mm_per_s2),
                fmt::format("{}: accel_mm_per_s2 must be > 0, got {}", what, m.accel_mm_per_s2));
  CheckArgument(positive(m.angular_speed_rad_per_s),
                fmt::format("{}: angular_speed_rad_per_s must be > 0, got {}", what,
                            m.angular_speed_rad_per_s));
  CheckArgument(positive(m.angular_accel_rad_per_s2),
                fmt::format("{}: angular_accel_rad_per_s2 must be > 0, got {}", what,
                            m.angular_accel_rad_per_s2));
}

// settle_time() (see sim_robot.h): the longer of the vibration's and the repeatability offset's
// time to fall below their parts of the 0.01 mm, rounded up to whole controller cycles.
CellDuration SettleTime(const SimRobotSettings& settings, const ArmSpec& arm) {
  constexpr double kVibrationBudgetMm = 0.009;
  constexpr double kOffsetBudgetMm = 0.001;
  const ServoSettings& servo = settings.servo;
  double vibration_s = 0.0;
  if (servo.vibration_gain > 0.0) {
    const double omega = 2.0 * kPi * servo.vibration_frequency_hz;
    const double zeta = std::min(servo.vibration_damping_ratio, 0.999);
    const double tool_mm = settings.physical_T_wrist_tool.position_mm.norm();
    double sum_mm_per_s2 = 0.0;  // sum_j a_j lever_j
    for (int j = 0; j < kNumJoints; ++j) {
      // Distance from joint j's axis to the flange: its own a plus every a and d beyond it
      // (its own d runs along the axis).
      double lever_mm = std::abs(arm.dh[j].a_mm) + tool_mm;
      for (int i = j + 1; i < kNumJoints; ++i) {
        lever_mm += std::abs(arm.dh[i].a_mm) + std::abs(arm.dh[i].d_mm);
      }
      sum_mm_per_s2 += arm.limits.max_accel_rad_per_s2[j] * lever_mm;
    }
    const double amplitude_mm =
        4.0 * servo.vibration_gain * sum_mm_per_s2 / (omega * omega * std::sqrt(1.0 - zeta * zeta));
    if (amplitude_mm > kVibrationBudgetMm) {
      vibration_s = std::log(amplitude_mm / kVibrationBudgetMm) / (zeta * omega);
    }
  }
  double offset_s = 0.0;
  const double offset_mm = 2.0 * 5.0 * settings.repeatability.rp_mm / kRpPerSigma;
  if (offset_mm > kOffsetBudgetMm) {
    offset_s =
        settings.repeatability.settle_time_constant_s * std::log(offset_mm / kOffsetBudgetMm);
  }
  const double cycles = std::ceil(std::max(vibration_s, offset_s) / kCycleS);
  return SimClock::kCycle * static_cast<std::int64_t>(cycles);
}

// Moves `value` toward `target` by at most `step` in Euclidean norm.
template <typename V>
V RampToward(const V& value, const V& target, double step) {
  const V delta = target - value;
  const double norm = delta.norm();
  return norm <= step ? target : V(value + delta * (step / norm));
}

}  // namespace

void SimRobotSettings::Validate() const {
  const auto nonneg = [](double x) { return std::isfinite(x) && x >= 0.0; };
  const auto positive = [](double x) { return std::isfinite(x) && x > 0.0; };
  const KinematicErrorSettings& k = kinematic_errors;
  Check(!id.empty(), "id must not be empty");
  Check(nonneg(k.link_length_sigma_mm), "kinematic_errors.link_length_sigma_mm must be >= 0");
  Check(nonneg(k.twist_sigma_rad), "kinematic_errors.twist_sigma_rad must be >= 0");
  Check(nonneg(k.joint_zero_sigma_rad), "kinematic_errors.joint_zero_sigma_rad must be >= 0");
  for (int j = 0; j < kNumJoints; ++j) {
    Check(nonneg(k.compliance_rad_per_nm[j]), "kinematic_errors.compliance must be >= 0");
    Check(j == 1 || j == 2 || k.compliance_rad_per_nm[j] == 0.0,
          fmt::format("kinematic_errors.compliance of joint {} must be 0 (only J2 and J3 carry "
                      "gravity torque in this model)",
                      j + 1));
  }
  Check(nonneg(k.upper_arm_mass_kg) && nonneg(k.forearm_mass_kg) && nonneg(k.payload_mass_kg),
        "kinematic_errors masses must be >= 0");
  Check(nonneg(repeatability.rp_mm), "repeatability.rp_mm must be >= 0");
  Check(positive(repeatability.settle_time_constant_s),
        "repeatability.settle_time_constant_s must be > 0");
  Check(nonneg(servo.lag_s), "servo.lag_s must be >= 0");
  Check(positive(servo.vibration_frequency_hz) && servo.vibration_frequency_hz <= 100.0,
        "servo.vibration_frequency_hz must be in (0, 100]");
  Check(positive(servo.vibration_damping_ratio), "servo.vibration_damping_ratio must be > 0");
  Check(nonneg(servo.vibration_gain), "servo.vibration_gain must be >= 0");
  Check(nonneg(latch_link.min_latency_s) && nonneg(latch_link.max_latency_s) &&
            latch_link.min_latency_s <= latch_link.max_latency_s,
        "latch_link latencies must satisfy 0 <= min_latency_s <= max_latency_s");
  Check(nonneg(latch_link.spike_probability) && latch_link.spike_probability <= 1.0,
        "latch_link.spike_probability must be in [0, 1]");
  Check(nonneg(latch_link.spike_latency_s), "latch_link.spike_latency_s must be >= 0");
  Check(positive(jog.max_tcp_speed_mm_per_s) && positive(jog.max_angular_speed_rad_per_s) &&
            positive(jog.joint_speed_fraction) && jog.joint_speed_fraction <= 1.0 &&
            positive(jog.accel_mm_per_s2) && positive(jog.angular_accel_rad_per_s2) &&
            positive(jog.joint_accel_fraction) && jog.joint_accel_fraction <= 1.0,
        "jog limits must be > 0 (fractions <= 1)");
  Check(nonneg(stop_and_look_s), "stop_and_look_s must be >= 0");
  Check(positive(stop_decel_mm_per_s2) && positive(stop_decel_rad_per_s2),
        "stop decelerations must be > 0");
  Check(positive(max_tcp_speed_mm_per_s), "max_tcp_speed_mm_per_s must be > 0");
  const ReachabilityResult initial = ArmKinematics(StaubliTx60()).CheckJoints(initial_joints);
  Check(initial.reachable, "initial_joints: " + initial.message);
  Check(IsFinitePose(physical_T_wrist_tool), "physical_T_wrist_tool must be a finite pose");
}

SimRobot::SimRobot(const SimRobotSettings& settings, SimClock& clock)
    : Robot(settings.id, "robot", "Staubli TX60 (simulated)"),
      settings_((settings.Validate(), settings)),
      clock_(clock),
      physical_tool_(settings_.physical_T_wrist_tool),
      nominal_(StaubliTx60()),
      settle_time_(SettleTime(settings_, nominal_.spec())),
      settle_rng_(Rng::DeriveSeed(settings.seed, "robot.repeatability")),
      latch_rng_(Rng::DeriveSeed(settings.seed, "robot.latch_link")),
      lifecycle_(settings.id) {
  // The true arm: every DH parameter perturbed by its own seeded draw.
  Rng rng(Rng::DeriveSeed(settings_.seed, "robot.kinematic_errors"));
  const KinematicErrorSettings& k = settings_.kinematic_errors;
  true_dh_ = nominal_.spec().dh;
  for (DhJoint& joint : true_dh_) {
    joint.a_mm += rng.Normal(k.link_length_sigma_mm);
    joint.d_mm += rng.Normal(k.link_length_sigma_mm);
    joint.alpha_rad += rng.Normal(k.twist_sigma_rad);
    joint.theta_offset_rad += rng.Normal(k.joint_zero_sigma_rad);
  }

  q_cmd_ = q_enc_ = q_enc_prev_ = q_enc_prev2_ = settings_.initial_joints;
  vibration_.setZero();
  vibration_rate_.setZero();
  settle_target_ = DrawSettleOffset(q_enc_);
  settle_offset_ = settle_target_;
  previous_tcp_ = ToolOf(q_enc_).translation();
  UpdateState(CellTime{});
  clock_.AddDevice(*this);
}

SimRobot::~SimRobot() { clock_.RemoveDevice(*this); }

// ---------------------------------------------------------------------------------------------
// Lifecycle.

Lifecycle SimRobot::state() const {
  std::lock_guard lock(mutex_);
  return lifecycle_.state();
}

std::string SimRobot::fault_reason() const {
  std::lock_guard lock(mutex_);
  return lifecycle_.fault_reason();
}

void SimRobot::Configure() {
  std::lock_guard lock(mutex_);
  lifecycle_.Configure();
  RefreshMode();
}

void SimRobot::Activate() {
  std::lock_guard lock(mutex_);
  if (estop_engaged_) {
    throw DriverError(DriverErrorReason::kEmergencyStop,
                      "Activate refused: emergency stop engaged; release it and Reset() first");
  }
  if (link_lost_) {
    throw DriverError(DriverErrorReason::kLinkLost, "Activate refused: controller link is down");
  }
  lifecycle_.Activate();
  RefreshMode();
}

void SimRobot::Deactivate() {
  std::lock_guard lock(mutex_);
  lifecycle_.Deactivate();
  if (!AtRest()) StopMotion(MotionStatus::kStopped);
  RefreshMode();
}

void SimRobot::Reset() {
  std::lock_guard lock(mutex_);
  if (lifecycle_.state() == Lifecycle::kFault && estop_pressed_) {
    throw DriverError(DriverErrorReason::kEmergencyStop,
                      "Reset refused: the emergency stop button is still pressed");
  }
  lifecycle_.Reset();
  estop_engaged_ = false;
  RefreshMode();
}

// ---------------------------------------------------------------------------------------------
// Reads and queries.

RobotState SimRobot::ReadState() const {
  std::lock_guard lock(mutex_);
  lifecycle_.RequireConfigured();
  RobotState state = received_state_;
  state.faults.link_lost = link_lost_;
  return state;
}

std::vector<RobotState> SimRobot::ReadStatesSince(std::uint64_t after_sequence) const {
  std::lock_guard lock(mutex_);
  lifecycle_.RequireConfigured();
  // The history is ordered by sequence: find the first newer state by bisection.
  const auto first = std::upper_bound(
      history_.begin(), history_.end(), after_sequence,
      [](std::uint64_t seq, const RobotState& state) { return seq < state.sequence; });
  return std::vector<RobotState>(first, history_.end());
}

ReachabilityResult SimRobot::CheckReachable(const Pose& T_base_tool) const {
  std::lock_guard lock(mutex_);
  lifecycle_.RequireConfigured();
  if (!IsFinitePose(T_base_tool)) {
    ReachabilityResult result;
    result.reason = DriverErrorReason::kInvalidArgument;
    result.message = "target pose must be finite with a non-zero quaternion";
    return result;
  }
  return nominal_.SolveNearest(T_base_tool.ToIsometry() * T_wrist_tool_.inverse(), q_cmd_);
}

ReachabilityResult SimRobot::CheckJoints(const JointVector& joints) const {
  std::lock_guard lock(mutex_);
  lifecycle_.RequireConfigured();
  return nominal_.CheckJoints(joints);
}

std::vector<JointVector> SimRobot::InverseKinematics(const Pose& T_base_tool) const {
  std::lock_guard lock(mutex_);
  lifecycle_.RequireConfigured();
  CheckArgument(IsFinitePose(T_base_tool), "InverseKinematics: target pose must be finite");
  return nominal_.SolveWithinLimits(T_base_tool.ToIsometry() * T_wrist_tool_.inverse(), q_cmd_);
}

Pose SimRobot::tool() const {
  std::lock_guard lock(mutex_);
  return Pose::FromIsometry(T_wrist_tool_);
}

// ---------------------------------------------------------------------------------------------
// Motion commands.

void SimRobot::RequireMotionAllowed(const char* what) const {
  lifecycle_.RequireConfigured();
  if (estop_engaged_) {
    throw DriverError(DriverErrorReason::kEmergencyStop,
                      fmt::format("{} refused: emergency stop engaged", what));
  }
  if (protective_stop_) {
    throw DriverError(DriverErrorReason::kProtectiveStop,
                      fmt::format("{} refused: protective stop ({}); ResetProtectiveStop() first",
                                  what, protective_stop_reason_));
  }
  if (link_lost_) {
    throw DriverError(DriverErrorReason::kLinkLost,
                      fmt::format("{} refused: controller link is down", what));
  }
  lifecycle_.RequireActive(what);
}

bool SimRobot::InPosition() const {
  return (q_cmd_ - q_enc_).cwiseAbs().maxCoeff() < kInPositionRad;
}

bool SimRobot::AtRest() const { return followers_.empty() && !jog_.active && q_cmd_ == q_enc_; }

Eigen::Isometry3d SimRobot::ToolOf(const JointVector& q) const {
  return nominal_.ForwardKinematics(q) * T_wrist_tool_;
}

std::uint64_t SimRobot::StartMotion(std::deque<std::unique_ptr<PathFollower>> followers) {
  followers_ = std::move(followers);
  stopping_ = false;
  was_at_rest_ = false;
  motion_status_ = MotionStatus::kRunning;
  pending_status_ = MotionStatus::kCompleted;
  ++motion_id_;
  RefreshMode();
  return motion_id_;
}

std::uint64_t SimRobot::MoveJoints(const JointVector& target, const JointMotion& motion) {
  std::lock_guard lock(mutex_);
  RequireMotionAllowed("MoveJoints");
  return MoveJointsLocked(target, motion);
}

std::uint64_t SimRobot::MoveJointsLocked(const JointVector& target, const JointMotion& motion) {
  const auto fraction = [](double x) { return std::isfinite(x) && x > 0.0 && x <= 1.0; };
  CheckArgument(fraction(motion.speed_fraction) && fraction(motion.accel_fraction),
                fmt::format("MoveJoints: speed_fraction and accel_fraction must be in (0, 1], "
                            "got {} and {}",
                            motion.speed_fraction, motion.accel_fraction));
  const ReachabilityResult check = nominal_.CheckJoints(target);
  if (!check.reachable) {
    throw DriverError(check.reason, "MoveJoints: target " + check.message, check.joint_index);
  }
  if (!AtRest()) {
    throw DriverError(DriverErrorReason::kRobotMoving,
                      "MoveJoints refused: the robot is moving; Stop() and wait first");
  }
  // Synchronised profile on s in [0, 1]: the joint needing the longest time sets the pace.
  const JointLimits& limits = nominal_.limits();
  const JointVector delta = (target - q_cmd_).cwiseAbs();
  ScalingLimits scaling{1e6, 1e6, 1e6};
  for (int j = 0; j < kNumJoints; ++j) {
    if (delta[j] < 1e-12) continue;
    scaling.speed =
        std::min(scaling.speed, motion.speed_fraction * limits.max_speed_rad_per_s[j] / delta[j]);
    scaling.accel =
        std::min(scaling.accel, motion.accel_fraction * limits.max_accel_rad_per_s2[j] / delta[j]);
    scaling.stop_decel = std::min(scaling.stop_decel, limits.max_accel_rad_per_s2[j] / delta[j]);
  }
  std::deque<std::unique_ptr<PathFollower>> followers;
  followers.push_back(
      std::make_unique<PathFollower>(std::make_unique<JointLinePath>(q_cmd_, target), scaling));
  return StartMotion(std::move(followers));
}

std::uint64_t SimRobot::MoveJointsToPose(const Pose& T_base_tool, const JointMotion& motion) {
  std::lock_guard lock(mutex_);
  RequireMotionAllowed("MoveJointsToPose");
  CheckArgument(IsFinitePose(T_base_tool), "MoveJointsToPose: target pose must be finite");
  const ReachabilityResult ik =
      nominal_.SolveNearest(T_base_tool.ToIsometry() * T_wrist_tool_.inverse(), q_cmd_);
  if (!ik.reachable) {
    throw DriverError(ik.reason, "MoveJointsToPose: " + ik.message, ik.joint_index);
  }
  return MoveJointsLocked(ik.joints, motion);
}

ScalingLimits SimRobot::CartesianLimits(const CartesianPath& path,
                                        const CartesianMotion& motion) const {
  if (path.rotation_only()) {
    return {motion.angular_speed_rad_per_s, motion.angular_accel_rad_per_s2,
            settings_.stop_decel_rad_per_s2};
  }
  // s is in mm; the orientation turns by at most k rad per mm, so an angular limit w gives w / k.
  const double k = path.max_rotation_per_length();
  ScalingLimits limits{motion.speed_mm_per_s, motion.accel_mm_per_s2,
                       settings_.stop_decel_mm_per_s2};
  if (k > 0.0) {
    limits.speed = std::min(limits.speed, motion.angular_speed_rad_per_s / k);
    limits.accel = std::min(limits.accel, motion.angular_accel_rad_per_s2 / k);
    limits.stop_decel = std::min(limits.stop_decel, settings_.stop_decel_rad_per_s2 / k);
  }
  return limits;
}

std::unique_ptr<PathFollower> SimRobot::PlanLine(const Eigen::Isometry3d& T_start,
                                                 const Eigen::Isometry3d& T_end,
                                                 const CartesianMotion& motion,
                                                 const JointVector& q_start,
                                                 JointVector* q_end) const {
  std::unique_ptr<CartesianPath> path =
      CartesianPath::Line(nominal_, T_wrist_tool_, T_start, T_end);
  if (path->length() < 1e-9) {  // already there
    *q_end = q_start;
    return std::make_unique<PathFollower>(std::make_unique<JointLinePath>(q_start, q_start),
                                          ScalingLimits{1e6, 1e6, 1e6});
  }
  const ScalingLimits limits = CartesianLimits(*path, motion);
  const ReachabilityResult check =
      PathFollower::Validate(*path, limits, q_start, nominal_.limits(), kCycleS);
  if (!check.reachable) {
    throw DriverError(check.reason, "MoveLinear: " + check.message, check.joint_index);
  }
  *q_end = check.joints;
  return std::make_unique<PathFollower>(std::move(path), limits);
}

std::uint64_t SimRobot::MoveLinear(const Pose& T_base_tool, const CartesianMotion& motion) {
  std::lock_guard lock(mutex_);
  RequireMotionAllowed("MoveLinear");
  CheckArgument(IsFinitePose(T_base_tool), "MoveLinear: target pose must be finite");
  CheckCartesianMotion(motion, settings_.max_tcp_speed_mm_per_s, "MoveLinear");
  if (!AtRest()) {
    throw DriverError(DriverErrorReason::kRobotMoving,
                      "MoveLinear refused: the robot is moving; Stop() and wait first");
  }
  JointVector q_end;
  std::deque<std::unique_ptr<PathFollower>> followers;
  followers.push_back(PlanLine(ToolOf(q_cmd_), T_base_tool.ToIsometry(), motion, q_cmd_, &q_end));
  return StartMotion(std::move(followers));
}

void SimRobot::CheckPathArguments(std::span<const Pose> T_base_tool, const PathMotion& motion,
                                  const char* what) const {
  CheckArgument(!T_base_tool.empty(), fmt::format("{}: the path has no poses", what));
  for (std::size_t i = 0; i < T_base_tool.size(); ++i) {
    CheckArgument(IsFinitePose(T_base_tool[i]), fmt::format("{}: pose {} must be finite", what, i));
  }
  CheckCartesianMotion(motion.motion, settings_.max_tcp_speed_mm_per_s, what);
  CheckArgument(
      std::isfinite(motion.blend_radius_mm) && motion.blend_radius_mm >= 0.0,
      fmt::format("{}: blend_radius_mm must be >= 0, got {}", what, motion.blend_radius_mm));
}

std::deque<std::unique_ptr<PathFollower>> SimRobot::PlanPath(const JointVector& q_start,
                                                             std::span<const Pose> T_base_tool,
                                                             const PathMotion& motion) const {
  std::deque<std::unique_ptr<PathFollower>> followers;
  if (!motion.blended) {
    Eigen::Isometry3d T_from = ToolOf(q_start);
    JointVector q_from = q_start;
    for (std::size_t i = 0; i < T_base_tool.size(); ++i) {
      const Eigen::Isometry3d T_to = T_base_tool[i].ToIsometry();
      JointVector q_to;
      try {
        followers.push_back(PlanLine(T_from, T_to, motion.motion, q_from, &q_to));
      } catch (const DriverError& e) {
        throw DriverError(e.reason(), fmt::format("MovePath segment to pose {}: {}", i, e.what()),
                          e.joint_index());
      }
      T_from = T_to;
      q_from = q_to;
    }
  } else {
    std::vector<Eigen::Isometry3d> vias{ToolOf(q_start)};
    for (const Pose& pose : T_base_tool) vias.push_back(pose.ToIsometry());
    std::unique_ptr<CartesianPath> path =
        CartesianPath::Blended(nominal_, T_wrist_tool_, vias, motion.blend_radius_mm);
    const ScalingLimits limits = CartesianLimits(*path, motion.motion);
    const ReachabilityResult check =
        PathFollower::Validate(*path, limits, q_start, nominal_.limits(), kCycleS);
    if (!check.reachable) {
      throw DriverError(check.reason, "MovePath (blended): " + check.message, check.joint_index);
    }
    followers.push_back(std::make_unique<PathFollower>(std::move(path), limits));
  }
  return followers;
}

std::uint64_t SimRobot::MovePath(std::span<const Pose> T_base_tool, const PathMotion& motion) {
  std::lock_guard lock(mutex_);
  RequireMotionAllowed("MovePath");
  CheckPathArguments(T_base_tool, motion, "MovePath");
  if (!AtRest()) {
    throw DriverError(DriverErrorReason::kRobotMoving,
                      "MovePath refused: the robot is moving; Stop() and wait first");
  }
  return StartMotion(PlanPath(q_cmd_, T_base_tool, motion));
}

ReachabilityResult SimRobot::CheckPath(const JointVector& start, std::span<const Pose> T_base_tool,
                                       const PathMotion& motion) const {
  std::lock_guard lock(mutex_);
  lifecycle_.RequireConfigured();
  ReachabilityResult result;
  try {
    CheckPathArguments(T_base_tool, motion, "CheckPath");
    ReachabilityResult joints = nominal_.CheckJoints(start);
    if (!joints.reachable) return joints;
    (void)PlanPath(start, T_base_tool, motion);
  } catch (const DriverError& e) {
    result.reason = e.reason();
    result.message = e.what();
    result.joint_index = e.joint_index();
    return result;
  }
  result.reachable = true;
  result.joints = start;
  return result;
}

void SimRobot::Jog(const JogCommand& command) {
  std::lock_guard lock(mutex_);
  RequireMotionAllowed("Jog");
  CheckArgument(command.velocity.allFinite(), "Jog: velocity must be finite");
  CheckArgument(command.hold > CellDuration::zero() && command.hold <= std::chrono::seconds(5),
                fmt::format("Jog: hold must be in (0, 5] s, got {} s", ToSeconds(command.hold)));
  if (!jog_.active && !AtRest()) {
    throw DriverError(DriverErrorReason::kRobotMoving,
                      "Jog refused: a motion is running; Stop() and wait first");
  }
  if (jog_.active && jog_.frame != command.frame) {
    throw DriverError(DriverErrorReason::kRobotMoving,
                      "Jog refused: cannot change the jog frame while jogging; let it stop first");
  }
  const JogSettings& js = settings_.jog;
  Twist target = command.velocity;
  if (command.frame == JogFrame::kJoint) {
    double scale = 1.0;
    for (int j = 0; j < kNumJoints; ++j) {
      const double limit = js.joint_speed_fraction * nominal_.limits().max_speed_rad_per_s[j];
      if (std::abs(target[j]) > limit) scale = std::min(scale, limit / std::abs(target[j]));
    }
    target *= scale;  // keeps the direction in joint space
  } else {
    const double v = target.head<3>().norm();
    const double w = target.tail<3>().norm();
    if (v > js.max_tcp_speed_mm_per_s) target.head<3>() *= js.max_tcp_speed_mm_per_s / v;
    if (w > js.max_angular_speed_rad_per_s) target.tail<3>() *= js.max_angular_speed_rad_per_s / w;
  }
  if (!jog_.active) {
    jog_ = JogState{};
    jog_.active = true;
    jog_.frame = command.frame;
    StartMotion({});
  }
  jog_.target = target;
  jog_.expires = time_ + command.hold;
}

void SimRobot::StopMotion(MotionStatus status) {
  stopping_ = true;
  pending_status_ = status;
  if (!followers_.empty()) {
    followers_.front()->RequestStop();
    followers_.resize(1);
  }
  jog_.target.setZero();
  jog_.expires = time_;
  RefreshMode();
}

void SimRobot::Stop() {
  std::lock_guard lock(mutex_);
  if (!AtRest()) StopMotion(MotionStatus::kStopped);
}

void SimRobot::ResetProtectiveStop() {
  std::lock_guard lock(mutex_);
  lifecycle_.RequireConfigured();
  if (!protective_stop_) {
    throw DriverError(DriverErrorReason::kInvalidTransition,
                      "ResetProtectiveStop: there is no protective stop to reset");
  }
  if (!AtRest()) {
    throw DriverError(DriverErrorReason::kRobotMoving,
                      "ResetProtectiveStop refused: the robot is still ramping down");
  }
  protective_stop_ = false;
  protective_stop_reason_.clear();
  RefreshMode();
}

void SimRobot::SetTool(const Pose& T_wrist_tool) {
  std::lock_guard lock(mutex_);
  lifecycle_.RequireConfigured();
  CheckArgument(IsFinitePose(T_wrist_tool), "SetTool: tool pose must be finite");
  if (!AtRest()) {
    throw DriverError(DriverErrorReason::kRobotMoving, "SetTool refused: the robot is moving");
  }
  T_wrist_tool_ = T_wrist_tool.ToIsometry();
  previous_tcp_ = ToolOf(q_enc_).translation();  // no speed spike from the TCP jumping
}

bool SimRobot::WaitMotionDone(CellDuration timeout) {
  return clock_.WaitUntil(
      [this] {
        std::lock_guard lock(mutex_);
        return AtRest();
      },
      clock_.now() + timeout);
}

RobotState SimRobot::ReadStoppedPose() {
  {
    std::lock_guard lock(mutex_);
    lifecycle_.RequireConfigured();
    if (link_lost_) {
      throw DriverError(DriverErrorReason::kLinkLost, "ReadStoppedPose: controller link is down");
    }
    if (!AtRest()) {
      throw DriverError(DriverErrorReason::kRobotMoving,
                        "ReadStoppedPose needs the robot at rest; WaitMotionDone() first");
    }
  }
  // The request/response round trip over the controller's slow channel.
  clock_.SleepFor(SecondsToDuration(settings_.stop_and_look_s));
  std::lock_guard lock(mutex_);
  if (link_lost_) {
    throw DriverError(DriverErrorReason::kLinkLost,
                      "ReadStoppedPose: controller link went down during the request");
  }
  return state_;
}

std::vector<LatchedPose> SimRobot::ReadLatchedPoses() {
  std::lock_guard lock(mutex_);
  lifecycle_.RequireConfigured();
  std::vector<LatchedPose> out;
  out.swap(arrived_);
  return out;
}

// ---------------------------------------------------------------------------------------------
// Simulation inputs and faults.

std::uint64_t SimRobot::FireTrigger() {
  std::lock_guard lock(mutex_);
  LatchedPose pose;
  pose.sequence = ++latch_sequence_;
  pose.time = state_.time;
  pose.joints = state_.joints;
  pose.T_base_wrist = state_.T_base_wrist;
  pose.T_base_tool = state_.T_base_tool;
  Latch(std::move(pose));
  return latch_sequence_;
}

void SimRobot::LatchAt(std::uint64_t sequence, CellTime time) {
  std::lock_guard lock(mutex_);
  const CellTime previous = time_ - SimClock::kCycle;
  time = std::clamp(time, previous, time_);
  const double f = ToSeconds(time - previous) / kCycleS;
  LatchedPose pose;
  pose.sequence = sequence;
  pose.time = time;
  pose.joints = f >= 1.0 ? q_enc_ : JointVector(q_enc_prev_ + f * (q_enc_ - q_enc_prev_));
  const Eigen::Isometry3d T_base_wrist = nominal_.ForwardKinematics(pose.joints);
  pose.T_base_wrist = Pose::FromIsometry(T_base_wrist);
  pose.T_base_tool = Pose::FromIsometry(T_base_wrist * T_wrist_tool_);
  Latch(std::move(pose));
}

void SimRobot::Latch(LatchedPose pose) {
  // Always two draws per latch, so the stream does not depend on which branch is taken.
  const LatchLinkSettings& link = settings_.latch_link;
  double latency = latch_rng_.Uniform(link.min_latency_s, link.max_latency_s);
  if (latch_rng_.Uniform() < link.spike_probability) {
    latency = std::max(latency, link.spike_latency_s);
  }
  CellDuration delay = SecondsToDuration(latency);
  if (pose.time < spike_until_) delay = std::max(delay, spike_latency_);
  // FIFO link: a pose never overtakes the one before it.
  const CellTime arrival = std::max(pose.time + delay, last_arrival_);
  last_arrival_ = arrival;
  in_flight_.push_back({std::move(pose), arrival});
}

void SimRobot::ProtectiveStopLocked(const std::string& reason) {
  if (estop_engaged_) return;
  protective_stop_ = true;
  protective_stop_reason_ = reason;
  if (!AtRest()) StopMotion(MotionStatus::kAborted);
  RefreshMode();
}

void SimRobot::TriggerProtectiveStop(const std::string& reason) {
  std::lock_guard lock(mutex_);
  ProtectiveStopLocked(reason);
}

void SimRobot::InjectLatencySpike(CellDuration latency, CellDuration window) {
  std::lock_guard lock(mutex_);
  spike_latency_ = latency;
  spike_until_ = time_ + window;
}

void SimRobot::SetLinkLost(bool lost) {
  std::lock_guard lock(mutex_);
  link_lost_ = lost;
}

void SimRobot::PressEmergencyStop() {
  std::lock_guard lock(mutex_);
  estop_pressed_ = true;
  estop_engaged_ = true;
  // Category 0: power off, the brakes hold the motors where they are.
  followers_.clear();
  jog_ = JogState{};
  stopping_ = false;
  q_cmd_ = q_enc_;
  if (motion_status_ == MotionStatus::kRunning) motion_status_ = MotionStatus::kAborted;
  lifecycle_.Fault("emergency stop pressed");
  RefreshMode();
}

void SimRobot::ReleaseEmergencyStop() {
  std::lock_guard lock(mutex_);
  estop_pressed_ = false;
}

// ---------------------------------------------------------------------------------------------
// The controller cycle.

void SimRobot::StepTrajectory(double dt) {
  while (!followers_.empty()) {
    PathFollower& follower = *followers_.front();
    if (follower.finished()) {
      // The last segment is done (the servo closes in on its end by itself); otherwise, stop
      // at each pose: the next segment starts once the servo is in position.
      if (followers_.size() == 1) {
        followers_.clear();
        return;
      }
      if (!InPosition()) return;
      followers_.pop_front();
      continue;
    }
    const ReachabilityResult next = follower.Advance(dt, q_cmd_);
    if (!next.reachable) {
      // Validation makes this unreachable in practice; a controller would fault the same way.
      followers_.clear();
      ProtectiveStopLocked("trajectory left the workspace: " + next.message);
      return;
    }
    const JointVector step = (next.joints - q_cmd_).cwiseAbs();
    for (int j = 0; j < kNumJoints; ++j) {
      if (step[j] > 1.5 * nominal_.limits().max_speed_rad_per_s[j] * dt) {
        followers_.clear();
        ProtectiveStopLocked(
            fmt::format("joint {} speed {:.2f} rad/s exceeds its limit", j + 1, step[j] / dt));
        return;
      }
    }
    q_cmd_ = next.joints;
    return;
  }
}

void SimRobot::AbortJog() {
  // The jog just halts, as on a teach pendant at a limit; the status says it did not end normally.
  jog_ = JogState{};
  pending_status_ = MotionStatus::kAborted;
}

void SimRobot::StepJog(double dt) {
  if (!jog_.active) return;
  const JogSettings& js = settings_.jog;
  const JointLimits& limits = nominal_.limits();
  const bool held = time_ < jog_.expires && !stopping_;
  Twist target = held ? jog_.target : Twist::Zero();

  if (jog_.frame == JogFrame::kJoint) {
    // The TCP speed limit applies to joint jogs too; the Jacobian changes with the pose.
    const Eigen::Matrix<double, 6, kNumJoints> J =
        nominal_.Jacobian(q_cmd_, T_wrist_tool_.translation());
    const double tcp_speed = (J.topRows<3>() * target).norm();
    if (tcp_speed > js.max_tcp_speed_mm_per_s) target *= js.max_tcp_speed_mm_per_s / tcp_speed;
    JointVector q_next = q_cmd_;
    for (int j = 0; j < kNumJoints; ++j) {
      const double accel =
          (stopping_ ? 1.0 : js.joint_accel_fraction) * limits.max_accel_rad_per_s2[j];
      jog_.current[j] =
          std::clamp(target[j], jog_.current[j] - accel * dt, jog_.current[j] + accel * dt);
      q_next[j] += jog_.current[j] * dt;
    }
    const ReachabilityResult check = nominal_.CheckJoints(q_next);
    if (!check.reachable) {
      AbortJog();
      return;
    }
    q_cmd_ = q_next;
  } else {
    const double lin_accel = stopping_ ? settings_.stop_decel_mm_per_s2 : js.accel_mm_per_s2;
    const double ang_accel =
        stopping_ ? settings_.stop_decel_rad_per_s2 : js.angular_accel_rad_per_s2;
    jog_.current.head<3>() =
        RampToward<Eigen::Vector3d>(jog_.current.head<3>(), target.head<3>(), lin_accel * dt);
    jog_.current.tail<3>() =
        RampToward<Eigen::Vector3d>(jog_.current.tail<3>(), target.tail<3>(), ang_accel * dt);
    const Eigen::Isometry3d T = ToolOf(q_cmd_);
    Eigen::Vector3d v = jog_.current.head<3>();
    Eigen::Vector3d w = jog_.current.tail<3>();
    if (jog_.frame == JogFrame::kTool) {
      v = T.linear() * v;
      w = T.linear() * w;
    }
    Eigen::Isometry3d T_next = T;
    T_next.translation() += v * dt;
    const double angle = w.norm() * dt;
    if (angle > 0.0) {
      T_next.linear() = Eigen::AngleAxisd(angle, w.normalized()).toRotationMatrix() * T.linear();
    }
    const ReachabilityResult next = nominal_.SolveNearest(T_next * T_wrist_tool_.inverse(), q_cmd_);
    if (!next.reachable) {
      AbortJog();
      return;
    }
    for (int j = 0; j < kNumJoints; ++j) {
      if (std::abs(next.joints[j] - q_cmd_[j]) > limits.max_speed_rad_per_s[j] * dt) {
        AbortJog();
        return;
      }
    }
    q_cmd_ = next.joints;
  }
  if (!held && jog_.current.isZero()) jog_.active = false;
}

JointVector SimRobot::GravityDeflection(const JointVector& q) const {
  const KinematicErrorSettings& k = settings_.kinematic_errors;
  JointVector deflection = JointVector::Zero();
  if (k.compliance_rad_per_nm[1] == 0.0 && k.compliance_rad_per_nm[2] == 0.0) return deflection;
  const DhFrames f = DhChainFrames(nominal_.spec().dh, q);
  const Eigen::Vector3d down(0.0, 0.0, -kGravity);
  const Eigen::Vector3d upper_arm = 0.5 * (f[1].translation() + f[2].translation());
  const Eigen::Vector3d forearm = 0.5 * (f[3].translation() + f[4].translation());
  const Eigen::Vector3d payload = f[6].translation();
  // Torque about the axis of joint j+1 (z of frame j through its origin) [N m]; mm -> m.
  const auto torque = [&](int frame, const Eigen::Vector3d& p, double mass) {
    const Eigen::Vector3d lever = (p - f[frame].translation()) * 1e-3;
    return f[frame].linear().col(2).dot(lever.cross(mass * down));
  };
  const double tau2 = torque(1, upper_arm, k.upper_arm_mass_kg) +
                      torque(1, forearm, k.forearm_mass_kg) + torque(1, payload, k.payload_mass_kg);
  const double tau3 = torque(2, forearm, k.forearm_mass_kg) + torque(2, payload, k.payload_mass_kg);
  deflection[1] = k.compliance_rad_per_nm[1] * tau2;
  deflection[2] = k.compliance_rad_per_nm[2] * tau3;
  return deflection;
}

Eigen::Isometry3d SimRobot::TrueFlange(const JointVector& encoder,
                                       const JointVector& link_offset) const {
  const JointVector link = encoder + link_offset;
  return DhForwardKinematics(true_dh_, link + GravityDeflection(link));
}

JointVector SimRobot::DrawSettleOffset(const JointVector& q) {
  if (settings_.repeatability.rp_mm == 0.0) return JointVector::Zero();
  const double sigma = settings_.repeatability.rp_mm / kRpPerSigma;
  Eigen::Vector3d e;
  for (int i = 0; i < 3; ++i) e[i] = settle_rng_.Normal(sigma);
  // Smallest joint offset that moves the flange by e (damped least squares, stays bounded
  // near singularities).
  const Eigen::Matrix<double, 3, kNumJoints> J =
      nominal_.Jacobian(q, Eigen::Vector3d::Zero()).topRows<3>();
  const Eigen::Matrix3d JJt = J * J.transpose() + Eigen::Matrix3d::Identity();
  return J.transpose() * JJt.ldlt().solve(e);
}

void SimRobot::UpdateState(CellTime now) {
  RobotState& s = state_;
  s.sequence = sequence_;
  s.time = now;
  s.joints = q_enc_;
  s.commanded_joints = q_cmd_;
  const Eigen::Isometry3d T_base_wrist = nominal_.ForwardKinematics(q_enc_);
  const Eigen::Isometry3d T_base_tool = T_base_wrist * T_wrist_tool_;
  s.T_base_wrist = Pose::FromIsometry(T_base_wrist);
  s.T_base_tool = Pose::FromIsometry(T_base_tool);
  s.tcp_speed_mm_per_s = (T_base_tool.translation() - previous_tcp_).norm() / kCycleS;
  previous_tcp_ = T_base_tool.translation();
  s.mode = CurrentMode();
  s.faults.protective_stop = protective_stop_;
  s.faults.emergency_stop = estop_engaged_;
  s.faults.link_lost = link_lost_;
  s.motion_id = motion_id_;
  s.motion_status = motion_status_;
  if (!link_lost_) {
    received_state_ = s;
    history_.push_back(s);
    if (history_.size() > kStateHistoryCycles) history_.pop_front();
  }
}

RobotMode SimRobot::CurrentMode() const {
  const bool at_rest = AtRest();
  if (estop_engaged_) return RobotMode::kEmergencyStop;
  if (protective_stop_) return RobotMode::kProtectiveStop;
  if (lifecycle_.state() != Lifecycle::kActive) {
    return at_rest ? RobotMode::kDisabled : RobotMode::kStopping;
  }
  if (at_rest) return RobotMode::kIdle;
  if (stopping_) return RobotMode::kStopping;
  return jog_.active ? RobotMode::kJogging : RobotMode::kMoving;
}

void SimRobot::RefreshMode() {
  // Commands and faults show in the state at once instead of at the next cycle, so that a
  // client reading the state right after a command sees it; the cycle's measured values (time,
  // joints, poses) stay those of the last cycle.
  state_.mode = CurrentMode();
  state_.faults.protective_stop = protective_stop_;
  state_.faults.emergency_stop = estop_engaged_;
  state_.motion_id = motion_id_;
  state_.motion_status = motion_status_;
  if (!link_lost_) received_state_ = state_;
}

void SimRobot::DeliverLatches(CellTime now) {
  if (link_lost_) return;
  while (!in_flight_.empty() && in_flight_.front().arrival <= now) {
    arrived_.push_back(in_flight_.front().pose);
    in_flight_.pop_front();
  }
}

void SimRobot::Step(CellTime now) {
  std::lock_guard lock(mutex_);
  const double dt = kCycleS;
  time_ = now;
  ++sequence_;

  if (!estop_engaged_) {
    StepTrajectory(dt);
    StepJog(dt);
  }

  // Servo: the encoder follows the setpoint with a first-order lag; with power off (e-stop) the
  // brakes hold it. In position it holds the setpoint exactly.
  q_enc_prev2_ = q_enc_prev_;
  q_enc_prev_ = q_enc_;
  if (!estop_engaged_) {
    const double lag = settings_.servo.lag_s;
    const double alpha = lag > 0.0 ? 1.0 - std::exp(-dt / lag) : 1.0;
    q_enc_ += alpha * (q_cmd_ - q_enc_);
    const bool holding = !jog_.active && (followers_.empty() || followers_.front()->finished());
    if (holding && InPosition()) q_enc_ = q_cmd_;
  }

  // Link-side vibration mode, driven by the motor acceleration (semi-implicit Euler substeps;
  // stable for omega * h << 1).
  const ServoSettings& servo = settings_.servo;
  if (servo.vibration_gain > 0.0) {
    const double omega = 2.0 * kPi * servo.vibration_frequency_hz;
    const JointVector accel = (q_enc_ - 2.0 * q_enc_prev_ + q_enc_prev2_) / (dt * dt);
    const double h = dt / kVibrationSubsteps;
    for (int i = 0; i < kVibrationSubsteps; ++i) {
      const JointVector a = -2.0 * servo.vibration_damping_ratio * omega * vibration_rate_ -
                            omega * omega * vibration_ - servo.vibration_gain * accel;
      vibration_rate_ += h * a;
      vibration_ += h * vibration_rate_;
    }
  }

  // Coming to rest: the motion's final status, and the arm settles into a new link-side offset.
  const bool at_rest = AtRest();
  if (at_rest && !was_at_rest_) {
    if (motion_status_ == MotionStatus::kRunning) motion_status_ = pending_status_;
    stopping_ = false;
    settle_target_ = DrawSettleOffset(q_enc_);
  }
  was_at_rest_ = at_rest;
  const double beta = 1.0 - std::exp(-dt / settings_.repeatability.settle_time_constant_s);
  settle_offset_ += beta * (settle_target_ - settle_offset_);

  UpdateState(now);
  DeliverLatches(now);
}

// ---------------------------------------------------------------------------------------------
// Ground truth.

Pose SimRobot::GroundTruth::T_base_wrist() const {
  std::lock_guard lock(robot_.mutex_);
  return Pose::FromIsometry(
      robot_.TrueFlange(robot_.q_enc_, robot_.vibration_ + robot_.settle_offset_));
}

Pose SimRobot::GroundTruth::T_base_tool() const {
  std::lock_guard lock(robot_.mutex_);
  return Pose::FromIsometry(
      robot_.TrueFlange(robot_.q_enc_, robot_.vibration_ + robot_.settle_offset_) *
      robot_.physical_tool_.ToIsometry());
}

Pose SimRobot::GroundTruth::physical_T_wrist_tool() const {
  std::lock_guard lock(robot_.mutex_);
  return robot_.physical_tool_;
}

void SimRobot::CrashTool(const Pose& T_wrist_tool) {
  if (!IsFinitePose(T_wrist_tool) || std::abs(T_wrist_tool.orientation.norm() - 1.0) > 1e-9) {
    throw DriverError(DriverErrorReason::kInvalidArgument,
                      "CrashTool: the tool pose must be finite with a unit quaternion");
  }
  std::lock_guard lock(mutex_);
  physical_tool_ = T_wrist_tool;
}

JointVector SimRobot::GroundTruth::link_joints() const {
  std::lock_guard lock(robot_.mutex_);
  return robot_.q_enc_ + robot_.vibration_ + robot_.settle_offset_;
}

Pose SimRobot::GroundTruth::TrueForwardKinematics(const JointVector& q) const {
  return Pose::FromIsometry(robot_.TrueFlange(q, JointVector::Zero()));
}

}  // namespace cellsrv::sim
