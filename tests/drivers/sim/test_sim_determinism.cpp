// Same seed and same commands: identical states, latches and ground truth; another seed: another
// arm.

#include <vector>

#include <gtest/gtest.h>

#include "sim_test_util.h"

namespace cellsrv::sim {
namespace {

using testing::ActiveArm;
using testing::PointingDown;

struct Recording {
  std::vector<RobotState> states;
  std::vector<LatchedPose> latches;
  std::vector<Pose> truth;
};

// A script touching every source of randomness: moves ending at rest (repeatability), a
// continuous path (vibration), jogging, triggers (link latency and spikes).
Recording RunScript(std::uint64_t seed) {
  SimRobotSettings settings = testing::DefaultSettings(seed);
  settings.latch_link.spike_probability = 0.05;
  ActiveArm arm(settings);
  SimRobot& robot = arm.robot;
  Recording rec;
  const auto record_for = [&](int cycles) {
    for (int i = 0; i < cycles; ++i) {
      arm.clock.StepCycles(1);
      if (i % 3 == 0) robot.FireTrigger();
      rec.states.push_back(robot.ReadState());
      rec.truth.push_back(robot.Truth().T_base_tool());
      for (const LatchedPose& pose : robot.ReadLatchedPoses()) rec.latches.push_back(pose);
    }
  };
  robot.MoveJointsToPose(PointingDown(450.0, -100.0, 300.0), JointMotion{});
  record_for(500);
  PathMotion path;
  path.blended = true;
  path.motion.speed_mm_per_s = 100.0;
  robot.MovePath(
      std::vector<Pose>{PointingDown(500.0, -50.0, 300.0), PointingDown(500.0, 50.0, 250.0),
                        PointingDown(420.0, 80.0, 280.0, 0.3)},
      path);
  record_for(1000);
  JogCommand jog;
  jog.frame = JogFrame::kTool;
  jog.velocity << 20.0, 0.0, 10.0, 0.0, 0.1, 0.0;
  robot.Jog(jog);
  record_for(200);
  robot.MoveLinear(PointingDown(450.0, 0.0, 300.0), CartesianMotion{});
  record_for(800);
  return rec;
}

TEST(SimDeterminismTest, SameSeedSameCommandsGiveIdenticalStatesAndLatches) {
  const Recording a = RunScript(42);
  const Recording b = RunScript(42);
  ASSERT_EQ(a.states.size(), b.states.size());
  for (std::size_t i = 0; i < a.states.size(); ++i) {
    ASSERT_EQ(a.states[i], b.states[i]) << "cycle " << i;
    ASSERT_EQ(a.truth[i], b.truth[i]) << "cycle " << i;
  }
  ASSERT_EQ(a.latches.size(), b.latches.size());
  EXPECT_GT(a.latches.size(), 600u);
  for (std::size_t i = 0; i < a.latches.size(); ++i) ASSERT_EQ(a.latches[i], b.latches[i]);
}

TEST(SimDeterminismTest, AnotherSeedGivesAnotherArm) {
  const Recording a = RunScript(42);
  const Recording c = RunScript(43);
  // The controller's view of commanded motion agrees; the physical arm does not.
  EXPECT_EQ(a.states[100].commanded_joints, c.states[100].commanded_joints);
  EXPECT_GT((a.truth.back().position_mm - c.truth.back().position_mm).norm(), 0.01);
}

}  // namespace
}  // namespace cellsrv::sim
