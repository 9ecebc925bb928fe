// Buffered synchronisation support: the position latch and its slow, in-order, lossless link,
// and the stop-and-look read.

#include <map>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "sim_test_util.h"

namespace cellsrv::sim {
namespace {

using testing::ActiveArm;
using ::testing::HasSubstr;
using testing::PointingDown;

TEST(SimLatchTest, EveryTriggerArrivesOnceInOrderWithTheEncoderPoseDespiteLatencySpikes) {
  ActiveArm arm(testing::DefaultSettings());
  SimRobot& robot = arm.robot;
  robot.SetTool(Pose{Eigen::Vector3d(0.0, 0.0, 100.0), Eigen::Quaterniond::Identity()});
  robot.MoveJointsToPose(PointingDown(420.0, -230.0, 260.0), JointMotion{});
  ASSERT_TRUE(robot.WaitMotionDone(std::chrono::seconds(10)));
  CartesianMotion motion;
  motion.speed_mm_per_s = 11.0;  // 460 mm in about 42 s: longer than the 40 s of triggers
  robot.MoveLinear(PointingDown(420.0, 230.0, 260.0), motion);

  constexpr int kTriggers = 2000;
  constexpr int kCyclesPerTrigger = 5;  // 50 Hz
  std::map<std::uint64_t, RobotState> at_trigger;
  std::vector<LatchedPose> received;
  std::vector<double> latency_s;
  const auto receive = [&] {
    for (LatchedPose& pose : robot.ReadLatchedPoses()) {
      latency_s.push_back(ToSeconds(arm.clock.now() - pose.time));
      received.push_back(std::move(pose));
    }
  };
  int triggers = 0;
  for (int cycle = 0; triggers < kTriggers; ++cycle) {
    arm.clock.StepCycles(1);
    if (cycle % 1250 == 300) {
      robot.InjectLatencySpike(std::chrono::seconds(1), std::chrono::milliseconds(100));
    }
    if (cycle % kCyclesPerTrigger == 0) {
      const std::uint64_t sequence = robot.FireTrigger();
      at_trigger[sequence] = robot.ReadState();
      ++triggers;
      ASSERT_EQ(at_trigger[sequence].mode, RobotMode::kMoving);
    }
    receive();
  }
  // The link drains within the longest latency.
  for (int cycle = 0; cycle < 300; ++cycle) {
    arm.clock.StepCycles(1);
    receive();
  }

  ASSERT_EQ(received.size(), static_cast<std::size_t>(kTriggers));
  for (int i = 0; i < kTriggers; ++i) {
    const LatchedPose& pose = received[i];
    ASSERT_EQ(pose.sequence, static_cast<std::uint64_t>(i + 1)) << "out of order or missing";
    const RobotState& state = at_trigger.at(pose.sequence);
    EXPECT_EQ(pose.time, state.time);
    EXPECT_EQ(pose.joints, state.joints);
    const Eigen::Isometry3d nominal = robot.nominal_kinematics().ForwardKinematics(state.joints);
    EXPECT_LT((pose.T_base_wrist.position_mm - nominal.translation()).norm(), 1e-9);
    EXPECT_LT(
        (pose.T_base_tool.position_mm - (nominal * robot.tool().ToIsometry()).translation()).norm(),
        1e-9);
  }
  const double min_latency = *std::min_element(latency_s.begin(), latency_s.end());
  const double max_latency = *std::max_element(latency_s.begin(), latency_s.end());
  int spiked = 0;
  for (double l : latency_s) spiked += l >= 0.99 ? 1 : 0;
  std::printf("%d latched poses, latency %.3f to %.3f s, %d at >= 1 s\n", kTriggers, min_latency,
              max_latency, spiked);
  EXPECT_GE(min_latency, 0.2);
  EXPECT_GE(max_latency, 1.0);
  EXPECT_LE(max_latency, 1.0 + 0.1);
  EXPECT_GE(spiked, 8 * 5);  // 8 injected spikes of 100 ms at 50 Hz, plus queued followers
}

TEST(SimLatchTest, LatchAtInterpolatesTheEncoderWithinTheCycle) {
  ActiveArm arm(testing::DefaultSettings());
  SimRobot& robot = arm.robot;
  JointVector target = robot.ReadState().joints;
  target[0] += 1.0;
  robot.MoveJoints(target, JointMotion{});
  arm.clock.StepCycles(50);
  const RobotState previous = robot.ReadState();
  arm.clock.StepCycles(1);
  const RobotState current = robot.ReadState();
  robot.LatchAt(77, current.time - std::chrono::milliseconds(1));  // 3/4 into the cycle
  arm.clock.SleepFor(std::chrono::milliseconds(400));
  const std::vector<LatchedPose> poses = robot.ReadLatchedPoses();
  ASSERT_EQ(poses.size(), 1u);
  EXPECT_EQ(poses[0].sequence, 77u);
  EXPECT_EQ(poses[0].time, current.time - std::chrono::milliseconds(1));
  const JointVector expected = previous.joints + 0.75 * (current.joints - previous.joints);
  EXPECT_LT((poses[0].joints - expected).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_NE(poses[0].joints, current.joints);
}

TEST(SimLatchTest, LinkLossHoldsLatchedPosesUntilTheLinkIsBack) {
  ActiveArm arm(testing::DefaultSettings());
  SimRobot& robot = arm.robot;
  robot.SetLinkLost(true);
  const std::uint64_t stale_sequence = robot.ReadState().sequence;
  for (int i = 0; i < 100; ++i) {
    robot.FireTrigger();
    arm.clock.StepCycles(5);
  }
  arm.clock.SleepFor(std::chrono::seconds(2));
  EXPECT_TRUE(robot.ReadLatchedPoses().empty());
  const RobotState stale = robot.ReadState();
  EXPECT_TRUE(stale.faults.link_lost);
  EXPECT_EQ(stale.sequence, stale_sequence);
  try {
    robot.MoveJoints(stale.joints, JointMotion{});
    FAIL();
  } catch (const DriverError& e) {
    EXPECT_EQ(e.reason(), DriverErrorReason::kLinkLost);
  }
  robot.SetLinkLost(false);
  arm.clock.StepCycles(1);
  const std::vector<LatchedPose> poses = robot.ReadLatchedPoses();
  ASSERT_EQ(poses.size(), 100u);
  for (std::size_t i = 0; i < poses.size(); ++i) EXPECT_EQ(poses[i].sequence, i + 1);
  EXPECT_GT(robot.ReadState().sequence, stale_sequence);
}

TEST(SimLatchTest, StopAndLookCostsHalfASecondAndNeedsTheRobotAtRest) {
  ActiveArm arm(testing::DefaultSettings());
  SimRobot& robot = arm.robot;
  const CellTime before = arm.clock.now();
  const RobotState state = robot.ReadStoppedPose();
  EXPECT_EQ(arm.clock.now() - before, std::chrono::milliseconds(500));
  EXPECT_EQ(state.time, arm.clock.now());
  EXPECT_EQ(state.mode, RobotMode::kIdle);

  JointVector target = state.joints;
  target[0] += 0.5;
  robot.MoveJoints(target, JointMotion{});
  try {
    robot.ReadStoppedPose();
    FAIL();
  } catch (const DriverError& e) {
    EXPECT_EQ(e.reason(), DriverErrorReason::kRobotMoving);
    EXPECT_THAT(e.what(), HasSubstr("WaitMotionDone() first"));
  }
}

}  // namespace
}  // namespace cellsrv::sim
