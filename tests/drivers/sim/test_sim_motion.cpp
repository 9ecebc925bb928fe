// Motion of the mock arm: continuous-path tracking error grows with speed (servo lag, vibration),
// blended paths cut corners within the blend radius, category 2 stops ramp down, lifecycle and
// safety states gate motion, jog is speed limited.

#include <algorithm>
#include <cmath>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "sim_test_util.h"

namespace cellsrv::sim {
namespace {

using testing::ActiveArm;
using ::testing::HasSubstr;
using testing::PointingDown;
using testing::RunUntilRest;

// RMS distance over a straight-line move between the physical tool tip and the commanded point
// of the line: where the true arm puts the tool at the joints the trajectory generator
// commanded in that cycle (so that the static kinematic error, common to both, cancels).
double LineTrackingRms(const SimRobotSettings& settings, double speed_mm_per_s) {
  ActiveArm arm(settings);
  arm.robot.SetTool(settings.physical_T_wrist_tool);
  arm.robot.MoveJointsToPose(PointingDown(420.0, -30.0, 280.0), JointMotion{});
  EXPECT_TRUE(arm.robot.WaitMotionDone(std::chrono::seconds(10)));
  arm.clock.SleepFor(std::chrono::seconds(2));
  CartesianMotion motion;
  motion.speed_mm_per_s = speed_mm_per_s;
  arm.robot.MoveLinear(PointingDown(420.0, 30.0, 280.0), motion);
  const Eigen::Isometry3d T_wrist_tool = settings.physical_T_wrist_tool.ToIsometry();
  double sum = 0.0;
  int n = 0;
  EXPECT_TRUE(RunUntilRest(
      arm,
      [&](const RobotState& state) {
        const Eigen::Vector3d commanded =
            (arm.robot.Truth().TrueForwardKinematics(state.commanded_joints).ToIsometry() *
             T_wrist_tool)
                .translation();
        const Eigen::Vector3d physical = arm.robot.Truth().T_base_tool().position_mm;
        sum += (physical - commanded).squaredNorm();
        ++n;
      },
      100.0));
  return std::sqrt(sum / n);
}

TEST(SimMotionTest, ContinuousPathTrackingErrorGrowsWithSpeed) {
  SimRobotSettings settings = testing::DefaultSettings();
  settings.physical_T_wrist_tool.position_mm = Eigen::Vector3d(0.8, -1.1, 150.3);
  const double slow = LineTrackingRms(settings, 1.0);
  const double fast = LineTrackingRms(settings, 10.0);
  std::printf(
      "true tool tip vs commanded line: %.4f mm RMS at 1 mm/s, %.4f mm at 10 mm/s "
      "(ratio %.1f)\n",
      slow, fast, fast / slow);
  EXPECT_GE(fast, 2.0 * slow);
  EXPECT_GT(slow, 0.0);
}

TEST(SimMotionTest, WithErrorsOffTheTipTrailsTheNominalLineBySpeedTimesLag) {
  SimRobotSettings settings = testing::DefaultSettings();
  settings.kinematic_errors = KinematicErrorSettings{0.0, 0.0, 0.0, JointVector::Zero()};
  settings.repeatability.rp_mm = 0.0;
  const double slow = LineTrackingRms(settings, 1.0);
  const double fast = LineTrackingRms(settings, 10.0);
  // Lag 8 ms: 0.008 mm at 1 mm/s, 0.08 mm at 10 mm/s, plus ringing after the start.
  EXPECT_NEAR(fast, 10.0 * 0.008, 0.03);
  EXPECT_GE(fast, 2.0 * slow);
}

TEST(SimMotionTest, BlendedPathPassesNearButNotThroughViaPoints) {
  ActiveArm arm(testing::DefaultSettings());
  SimRobot& robot = arm.robot;
  robot.MoveJointsToPose(PointingDown(400.0, -100.0, 250.0), JointMotion{});
  ASSERT_TRUE(robot.WaitMotionDone(std::chrono::seconds(10)));
  const std::vector<Pose> path{PointingDown(500.0, -100.0, 250.0),
                               PointingDown(500.0, 0.0, 300.0, 0.2),
                               PointingDown(400.0, 100.0, 300.0, 0.2)};
  PathMotion motion;
  motion.blended = true;
  motion.blend_radius_mm = 10.0;
  motion.motion.speed_mm_per_s = 50.0;
  robot.MovePath(path, motion);
  std::vector<double> closest(path.size(), 1e9);
  double min_speed_mid_path = 1e9;
  int cycles = 0;
  ASSERT_TRUE(RunUntilRest(arm, [&](const RobotState& state) {
    for (std::size_t i = 0; i < path.size(); ++i) {
      closest[i] =
          std::min(closest[i], (state.T_base_tool.position_mm - path[i].position_mm).norm());
    }
    if (++cycles > 100 && closest[0] < 50.0 && closest[1] > 20.0) {
      min_speed_mid_path = std::min(min_speed_mid_path, state.tcp_speed_mm_per_s);
    }
  }));
  std::printf("blend radius 10 mm: closest approach %.3f mm and %.3f mm to the via points\n",
              closest[0], closest[1]);
  for (int i : {0, 1}) {
    EXPECT_GT(closest[i], 0.1) << "via " << i;
    EXPECT_LT(closest[i], motion.blend_radius_mm) << "via " << i;
  }
  EXPECT_LT(closest[2], 1e-6);          // the end is reached exactly
  EXPECT_GT(min_speed_mid_path, 40.0);  // continuous: no stop at the corner
  EXPECT_EQ(robot.ReadState().motion_status, MotionStatus::kCompleted);
}

TEST(SimMotionTest, PathWithoutBlendingStopsAtEachPose) {
  ActiveArm arm(testing::DefaultSettings());
  SimRobot& robot = arm.robot;
  robot.MoveJointsToPose(PointingDown(400.0, -100.0, 250.0), JointMotion{});
  ASSERT_TRUE(robot.WaitMotionDone(std::chrono::seconds(10)));
  const std::vector<Pose> path{PointingDown(450.0, -100.0, 250.0),
                               PointingDown(450.0, -50.0, 250.0)};
  robot.MovePath(path, PathMotion{});
  double closest = 1e9;
  double speed_there = 1e9;
  ASSERT_TRUE(RunUntilRest(arm, [&](const RobotState& state) {
    const double d = (state.T_base_tool.position_mm - path[0].position_mm).norm();
    if (d < closest) {
      closest = d;
      speed_there = state.tcp_speed_mm_per_s;
    }
  }));
  EXPECT_LT(closest, 1e-6);
  EXPECT_LT(speed_there, 1e-3);  // the last cycle's servo step into position
  EXPECT_LT((robot.ReadState().T_base_tool.position_mm - path[1].position_mm).norm(), 1e-6);
}

TEST(SimMotionTest, StopRampsTheSpeedDownMonotonicallyWithoutAJump) {
  ActiveArm arm(testing::DefaultSettings());
  SimRobot& robot = arm.robot;
  robot.MoveJointsToPose(PointingDown(350.0, -200.0, 300.0), JointMotion{});
  ASSERT_TRUE(robot.WaitMotionDone(std::chrono::seconds(10)));
  CartesianMotion motion;
  motion.speed_mm_per_s = 200.0;
  motion.accel_mm_per_s2 = 1000.0;
  const std::uint64_t id = robot.MoveLinear(PointingDown(550.0, 200.0, 300.0), motion);
  arm.clock.SleepFor(std::chrono::milliseconds(600));  // at full speed
  const RobotState before = robot.ReadState();
  ASSERT_NEAR(before.tcp_speed_mm_per_s, 200.0, 1.0);
  robot.Stop();
  EXPECT_EQ(robot.ReadState().mode, RobotMode::kStopping);
  std::vector<double> speeds{before.tcp_speed_mm_per_s};
  ASSERT_TRUE(
      RunUntilRest(arm, [&](const RobotState& s) { speeds.push_back(s.tcp_speed_mm_per_s); }));
  const double decel = robot.settings().stop_decel_mm_per_s2;
  const double dt = ToSeconds(SimClock::kCycle);
  for (std::size_t i = 1; i < speeds.size(); ++i) {
    // Monotonic; the last micrometre-per-second step is the servo snapping into position.
    EXPECT_LE(speeds[i], speeds[i - 1] + 1e-3) << "cycle " << i;
    EXPECT_LE(speeds[i - 1] - speeds[i], 1.05 * decel * dt) << "jump at cycle " << i;
  }
  EXPECT_LT(speeds.back(), 1e-3);
  // 200 mm/s at 2000 mm/s^2: 0.1 s of ramp plus the servo closing in.
  const double ramp_s = static_cast<double>(speeds.size()) * dt;
  EXPECT_GT(ramp_s, 0.1);
  EXPECT_LT(ramp_s, 0.35);
  const RobotState after = robot.ReadState();
  EXPECT_EQ(after.motion_id, id);
  EXPECT_EQ(after.motion_status, MotionStatus::kStopped);
  EXPECT_EQ(after.mode, RobotMode::kIdle);
  EXPECT_GT((after.T_base_tool.position_mm - Eigen::Vector3d(550.0, 200.0, 300.0)).norm(), 50.0);
}

// What the physical arm does after a motion is COMPLETED, cycle by cycle for 3 s: the true
// flange and tool tip relative to where they finally rest.
struct RingDown {
  double at_completion_mm = 0.0;  // the larger of flange and tool tip
  double within_10um_after_s = 0.0;
  double after_settle_time_mm = 0.0;  // the largest deviation from settle_time() on
};

RingDown WatchRingDown(ActiveArm& arm) {
  EXPECT_TRUE(RunUntilRest(arm, nullptr));
  EXPECT_EQ(arm.robot.ReadState().motion_status, MotionStatus::kCompleted);
  const double dt = ToSeconds(SimClock::kCycle);
  std::vector<Eigen::Vector3d> flange, tip;
  for (int i = 0; i <= static_cast<int>(3.0 / dt); ++i) {
    if (i > 0) arm.clock.StepCycles(1);
    flange.push_back(arm.robot.Truth().T_base_wrist().position_mm);
    tip.push_back(arm.robot.Truth().T_base_tool().position_mm);
  }
  const double settle_s = ToSeconds(arm.robot.settle_time());
  RingDown r;
  for (std::size_t i = 0; i < flange.size(); ++i) {
    const double d = std::max((flange[i] - flange.back()).norm(), (tip[i] - tip.back()).norm());
    if (i == 0) r.at_completion_mm = d;
    if (d > 0.01) r.within_10um_after_s = static_cast<double>(i + 1) * dt;
    if (static_cast<double>(i) * dt >= settle_s) {
      r.after_settle_time_mm = std::max(r.after_settle_time_mm, d);
    }
  }
  return r;
}

// COMPLETED means the trajectory ended and the encoders are in position; the arm's structure
// still rings then, measurably, and is at rest within 0.01 mm settle_time() later.
TEST(SimMotionTest, AfterCompletedTheArmComesToRestWithinItsSettleTime) {
  SimRobotSettings settings = testing::DefaultSettings();
  settings.physical_T_wrist_tool.position_mm = Eigen::Vector3d(0.0, 0.0, 150.0);
  ActiveArm arm(settings);
  SimRobot& robot = arm.robot;
  const double settle_s = ToSeconds(robot.settle_time());
  std::printf("settle_time() = %.3f s\n", settle_s);
  EXPECT_GT(settle_s, 0.3);
  EXPECT_LT(settle_s, 2.0);
  // A fast joint move (full speed and acceleration), an ordinary one, a fast straight line.
  JointVector far;
  far << DegToRad(-40.0), DegToRad(25.0), DegToRad(100.0), DegToRad(30.0), DegToRad(60.0),
      DegToRad(-45.0);
  robot.MoveJoints(far, JointMotion{1.0, 1.0});
  const RingDown fast_joints = WatchRingDown(arm);
  robot.MoveJointsToPose(PointingDown(420.0, 80.0, 260.0), JointMotion{});
  const RingDown joints = WatchRingDown(arm);
  CartesianMotion motion;
  motion.speed_mm_per_s = 250.0;
  motion.accel_mm_per_s2 = 2500.0;
  robot.MoveLinear(PointingDown(420.0, -120.0, 300.0), motion);
  const RingDown line = WatchRingDown(arm);
  for (const auto& [name, r] : {std::pair{"fast joint move", fast_joints},
                                std::pair{"joint move", joints}, std::pair{"linear move", line}}) {
    SCOPED_TRACE(name);
    std::printf(
        "%s: %.3f mm off the final rest at COMPLETED, within 0.01 mm after %.3f s, "
        "%.4f mm at most from settle_time() on\n",
        name, r.at_completion_mm, r.within_10um_after_s, r.after_settle_time_mm);
    EXPECT_GT(r.at_completion_mm, 0.02) << "the ringing after COMPLETED must be measurable";
    EXPECT_LE(r.within_10um_after_s, settle_s);
    EXPECT_LE(r.after_settle_time_mm, 0.01);
  }
}

TEST(SimMotionTest, MotionIsRefusedUnlessActive) {
  SimClock clock;
  SimRobot robot(testing::DefaultSettings(), clock);
  try {
    robot.ReadState();
    FAIL();
  } catch (const DriverError& e) {
    EXPECT_EQ(e.reason(), DriverErrorReason::kNotConfigured);
  }
  robot.Configure();
  EXPECT_EQ(robot.state(), Lifecycle::kInactive);
  const RobotState before = robot.ReadState();
  EXPECT_EQ(before.mode, RobotMode::kDisabled);
  JointVector target = before.joints;
  target[0] += 0.5;
  try {
    robot.MoveJoints(target, JointMotion{});
    FAIL() << "motion accepted while INACTIVE";
  } catch (const DriverError& e) {
    EXPECT_EQ(e.reason(), DriverErrorReason::kNotActive);
    EXPECT_THAT(e.what(),
                HasSubstr("MoveJoints refused: driver 'robot' is INACTIVE, needs ACTIVE"));
  }
  EXPECT_THROW(robot.Jog(JogCommand{}), DriverError);
  clock.StepCycles(100);
  EXPECT_EQ(robot.ReadState().joints, before.joints);
  robot.Activate();
  // Lifecycle transitions are checked.
  try {
    robot.Configure();
    FAIL();
  } catch (const DriverError& e) {
    EXPECT_EQ(e.reason(), DriverErrorReason::kInvalidTransition);
    EXPECT_THAT(e.what(), HasSubstr("needs state UNCONFIGURED, but it is ACTIVE"));
  }
}

TEST(SimMotionTest, ProtectiveStopHaltsAndMustBeReset) {
  ActiveArm arm(testing::DefaultSettings());
  SimRobot& robot = arm.robot;
  JointVector target = robot.ReadState().joints;
  target[0] += 1.0;
  robot.MoveJoints(target, JointMotion{});
  arm.clock.SleepFor(std::chrono::milliseconds(300));
  robot.TriggerProtectiveStop("light curtain interrupted");
  ASSERT_TRUE(RunUntilRest(arm, nullptr));
  RobotState state = robot.ReadState();
  EXPECT_EQ(state.mode, RobotMode::kProtectiveStop);
  EXPECT_TRUE(state.faults.protective_stop);
  EXPECT_EQ(state.motion_status, MotionStatus::kAborted);
  EXPECT_GT(std::abs(state.joints[0] - target[0]), 0.1);
  try {
    robot.MoveJoints(target, JointMotion{});
    FAIL() << "motion accepted in a protective stop";
  } catch (const DriverError& e) {
    EXPECT_EQ(e.reason(), DriverErrorReason::kProtectiveStop);
    EXPECT_THAT(e.what(), HasSubstr("light curtain interrupted"));
  }
  arm.clock.StepCycles(250);
  EXPECT_EQ(robot.ReadState().mode, RobotMode::kProtectiveStop) << "must not clear by itself";
  robot.ResetProtectiveStop();
  EXPECT_THROW(robot.ResetProtectiveStop(), DriverError);
  robot.MoveJoints(target, JointMotion{});
  ASSERT_TRUE(robot.WaitMotionDone(std::chrono::seconds(10)));
  state = robot.ReadState();
  EXPECT_EQ(state.motion_status, MotionStatus::kCompleted);
  EXPECT_EQ(state.joints, target);
}

TEST(SimMotionTest, EmergencyStopFaultsTheDriverUntilReleasedAndReset) {
  ActiveArm arm(testing::DefaultSettings());
  SimRobot& robot = arm.robot;
  JointVector target = robot.ReadState().joints;
  target[1] += 0.5;
  robot.MoveJoints(target, JointMotion{});
  arm.clock.SleepFor(std::chrono::milliseconds(300));
  robot.PressEmergencyStop();
  const JointVector held = robot.ReadState().joints;
  arm.clock.StepCycles(10);
  RobotState state = robot.ReadState();
  EXPECT_EQ(state.joints, held) << "category 0: the brakes hold at once";
  EXPECT_EQ(state.mode, RobotMode::kEmergencyStop);
  EXPECT_EQ(robot.state(), Lifecycle::kFault);
  EXPECT_EQ(robot.fault_reason(), "emergency stop pressed");
  try {
    robot.Reset();
    FAIL();
  } catch (const DriverError& e) {
    EXPECT_EQ(e.reason(), DriverErrorReason::kEmergencyStop);
  }
  robot.ReleaseEmergencyStop();
  robot.Reset();
  EXPECT_EQ(robot.state(), Lifecycle::kInactive);
  robot.Activate();
  robot.MoveJoints(target, JointMotion{});
  ASSERT_TRUE(robot.WaitMotionDone(std::chrono::seconds(10)));
  EXPECT_EQ(robot.ReadState().joints, target);
}

TEST(SimMotionTest, JogIsLimitedTo250MillimetresPerSecondAndStopsWhenReleased) {
  ActiveArm arm(testing::DefaultSettings());
  SimRobot& robot = arm.robot;
  // The limit applies at the TCP of the active tool.
  robot.SetTool(Pose{Eigen::Vector3d(0.0, 0.0, 150.0), Eigen::Quaterniond::Identity()});
  robot.MoveJointsToPose(PointingDown(350.0, -250.0, 300.0), JointMotion{});
  ASSERT_TRUE(robot.WaitMotionDone(std::chrono::seconds(10)));
  JogCommand jog;
  jog.frame = JogFrame::kBase;
  jog.velocity << 0.0, 1000.0, 0.0, 0.0, 0.0, 0.0;  // asks for 1 m/s
  double max_speed = 0.0;
  for (int i = 0; i < 100; ++i) {  // hold-to-run: refreshed every 20 ms
    robot.Jog(jog);
    for (int k = 0; k < 5; ++k) {
      arm.clock.StepCycles(1);
      max_speed = std::max(max_speed, robot.ReadState().tcp_speed_mm_per_s);
    }
    if (i == 0) {
      EXPECT_EQ(robot.ReadState().mode, RobotMode::kJogging);
    }
    if (robot.ReadState().T_base_tool.position_mm.y() > 150.0) break;
  }
  // Commanded exactly at the limit; the encoder, filtered in joint space, strays by < 0.01 %.
  EXPECT_LE(max_speed, 250.0 * 1.0001);
  EXPECT_GT(max_speed, 249.0);
  // Released: ramps down within the hold time plus the ramp.
  ASSERT_TRUE(RunUntilRest(arm, nullptr, 1.0));
  EXPECT_EQ(robot.ReadState().motion_status, MotionStatus::kCompleted);

  // Joint jog: the same TCP limit.
  JogCommand joint_jog;
  joint_jog.frame = JogFrame::kJoint;
  joint_jog.velocity << 10.0, 0.0, 0.0, 0.0, 0.0, 0.0;
  max_speed = 0.0;
  for (int i = 0; i < 20; ++i) {
    robot.Jog(joint_jog);
    arm.clock.StepCycles(5);
    max_speed = std::max(max_speed, robot.ReadState().tcp_speed_mm_per_s);
  }
  EXPECT_LE(max_speed, 250.0 + 1.0);  // limit applied at the commanded pose, lag adds a hair
  EXPECT_GT(max_speed, 100.0);
  robot.Stop();
  ASSERT_TRUE(RunUntilRest(arm, nullptr, 1.0));
  EXPECT_EQ(robot.ReadState().motion_status, MotionStatus::kStopped);
}

TEST(SimMotionTest, MovingRobotRefusesANewMoveAndToolChanges) {
  ActiveArm arm(testing::DefaultSettings());
  SimRobot& robot = arm.robot;
  JointVector target = robot.ReadState().joints;
  target[0] += 1.0;
  robot.MoveJoints(target, JointMotion{});
  arm.clock.StepCycles(10);
  try {
    robot.MoveJoints(target, JointMotion{});
    FAIL();
  } catch (const DriverError& e) {
    EXPECT_EQ(e.reason(), DriverErrorReason::kRobotMoving);
  }
  EXPECT_THROW(robot.SetTool(Pose{}), DriverError);
  EXPECT_THROW(robot.ReadStoppedPose(), DriverError);
  try {
    CartesianMotion bad;
    bad.speed_mm_per_s = -1.0;
    robot.Stop();
    ASSERT_TRUE(robot.WaitMotionDone(std::chrono::seconds(5)));
    robot.MoveLinear(PointingDown(400.0, 0.0, 300.0), bad);
    FAIL();
  } catch (const DriverError& e) {
    EXPECT_EQ(e.reason(), DriverErrorReason::kInvalidArgument);
    EXPECT_THAT(e.what(), HasSubstr("speed_mm_per_s must be in (0, 2000], got -1"));
  }
}

}  // namespace
}  // namespace cellsrv::sim
