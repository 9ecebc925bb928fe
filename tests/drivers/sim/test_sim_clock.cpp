// The simulated clock: stepped (as fast as possible, deterministic) and real time times a factor.

#include <atomic>
#include <chrono>
#include <limits>
#include <thread>

#include <gtest/gtest.h>

#include "cellsrv/drivers/sim/sim_clock.h"
#include "sim_test_util.h"

namespace cellsrv::sim {
namespace {

struct CountingDevice : SimDevice {
  void Step(CellTime now) override {
    ++steps;
    last = now;
  }
  std::atomic<int> steps{0};
  CellTime last{};
};

TEST(SimClockTest, SteppedModeAdvancesOnlyWhenAskedOrWaitedOn) {
  SimClock clock;
  CountingDevice device;
  clock.AddDevice(device);
  EXPECT_EQ(clock.now(), CellTime{});
  clock.StepCycles(3);
  EXPECT_EQ(clock.now(), CellTime(std::chrono::milliseconds(12)));
  EXPECT_EQ(device.last, clock.now());
  std::this_thread::sleep_for(std::chrono::milliseconds(20));
  EXPECT_EQ(device.steps, 3) << "no thread steps in stepped mode";
  // Waiting steps the simulation on the waiting thread, to the first cycle past the deadline.
  clock.SleepFor(std::chrono::milliseconds(10));
  EXPECT_EQ(clock.now(), CellTime(std::chrono::milliseconds(24)));
  int polls = 0;
  EXPECT_TRUE(clock.WaitUntil([&] { return ++polls == 4; }, clock.now() + std::chrono::seconds(1)));
  EXPECT_EQ(device.steps, 9);
  EXPECT_FALSE(clock.WaitUntil([] { return false; }, clock.now() + std::chrono::milliseconds(8)));
  clock.RemoveDevice(device);
}

TEST(SimClockTest, RealTimeModePacesSimulatedTimeToWallTimeTimesFactor) {
  SimClock clock;
  CountingDevice device;
  clock.AddDevice(device);
  clock.StartRealTime(10.0);
  EXPECT_TRUE(clock.real_time());
  EXPECT_THROW(clock.StepCycles(1), DriverError);
  const auto wall_start = std::chrono::steady_clock::now();
  clock.SleepFor(std::chrono::seconds(2));  // blocks; the thread steps
  const double wall_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - wall_start).count();
  clock.StopRealTime();
  EXPECT_FALSE(clock.real_time());
  // 2 s of simulated time at 10x: 0.2 s of wall time (generous bounds for loaded machines).
  EXPECT_GT(wall_s, 0.15);
  EXPECT_LT(wall_s, 1.0);
  clock.StepCycles(1);  // stepped again
  clock.RemoveDevice(device);
}

TEST(SimClockTest, ServerStyleUseWithAStepperThreadAndWaitingClients) {
  // The server runs the clock in real time (here free-running) while request threads wait.
  testing::ActiveArm arm(testing::DefaultSettings());
  arm.clock.StartRealTime(std::numeric_limits<double>::infinity());
  JointVector target = arm.robot.ReadState().joints;
  target[0] += 0.4;
  arm.robot.MoveJoints(target, JointMotion{});
  std::thread waiter([&] { EXPECT_TRUE(arm.robot.WaitMotionDone(std::chrono::seconds(30))); });
  waiter.join();
  const RobotState state = arm.robot.ReadStoppedPose();
  arm.clock.StopRealTime();
  EXPECT_EQ(state.joints, target);
  EXPECT_EQ(state.motion_status, MotionStatus::kCompleted);
  EXPECT_THROW(arm.clock.StartRealTime(0.0), DriverError);
}

}  // namespace
}  // namespace cellsrv::sim
