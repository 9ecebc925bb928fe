#pragma once

// Helpers shared by the mock-cell robot tests.

#include <chrono>
#include <cmath>
#include <functional>
#include <vector>

#include <Eigen/Geometry>

#include "cellsrv/drivers/sim/mock_cell.h"
#include "cellsrv/drivers/units.h"

namespace cellsrv::sim::testing {

/// A TCP pose at (x, y, z) mm pointing straight down (tool z = -base z), rotated `yaw_rad` about
/// the vertical.
inline Pose PointingDown(double x, double y, double z, double yaw_rad = 0.0) {
  Pose pose;
  pose.position_mm = Eigen::Vector3d(x, y, z);
  pose.orientation = Eigen::AngleAxisd(yaw_rad, Eigen::Vector3d::UnitZ()) *
                     Eigen::AngleAxisd(kPi, Eigen::Vector3d::UnitY());
  return pose;
}

/// Settings for tests: the struct defaults (the documented mock cell defaults) with `seed`.
inline SimRobotSettings DefaultSettings(std::uint64_t seed = 28) {
  SimRobotSettings settings;
  settings.seed = seed;
  return settings;
}

/// A configured, active arm on its own stepped clock.
struct ActiveArm {
  explicit ActiveArm(const SimRobotSettings& settings) : robot(settings, clock) {
    robot.Configure();
    robot.Activate();
  }
  SimClock clock;
  SimRobot robot;
};

/// Steps one cycle at a time until the latest motion is over (the robot at rest; or `max_s`
/// simulated seconds), calling `per_cycle` with the state after every cycle. Returns false on
/// timeout.
inline bool RunUntilRest(ActiveArm& arm, const std::function<void(const RobotState&)>& per_cycle,
                         double max_s = 120.0) {
  const auto cycles = static_cast<std::int64_t>(max_s / ToSeconds(SimClock::kCycle));
  for (std::int64_t i = 0; i < cycles; ++i) {
    arm.clock.StepCycles(1);
    const RobotState state = arm.robot.ReadState();
    if (per_cycle) per_cycle(state);
    if (state.motion_status != MotionStatus::kRunning) return true;
  }
  return false;
}

}  // namespace cellsrv::sim::testing
