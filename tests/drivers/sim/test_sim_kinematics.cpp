// Nominal kinematics of the simulated TX60: closed-form IK against FK in every configuration,
// and rejection of unreachable targets with their reason.

#include <array>
#include <cmath>
#include <string>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "cellsrv/drivers/sim/kinematics.h"
#include "cellsrv/drivers/sim/rng.h"
#include "cellsrv/drivers/units.h"
#include "sim_test_util.h"

namespace cellsrv::sim {
namespace {

using ::testing::HasSubstr;

double RotationError(const Eigen::Isometry3d& a, const Eigen::Isometry3d& b) {
  return Eigen::AngleAxisd(a.linear().transpose() * b.linear()).angle();
}

// Joint difference with q4 and q6 compared modulo a full turn (their range exceeds 360 deg).
double JointDistance(const JointVector& a, const JointVector& b) {
  JointVector d = a - b;
  d[3] = std::remainder(d[3], 2.0 * kPi);
  d[5] = std::remainder(d[5], 2.0 * kPi);
  return d.cwiseAbs().maxCoeff();
}

JointVector RandomJoints(Rng& rng, const JointLimits& limits) {
  JointVector q;
  for (int j = 0; j < kNumJoints; ++j) q[j] = rng.Uniform(limits.lower_rad[j], limits.upper_rad[j]);
  return q;
}

TEST(SimKinematicsTest, ZeroPositionIsTheCandleOfTheDataSheet) {
  const ArmKinematics arm(StaubliTx60());
  const Eigen::Isometry3d T = arm.ForwardKinematics(JointVector::Zero());
  // 375 base + 290 arm + 310 forearm + 70 flange, 20 mm lateral offset.
  EXPECT_NEAR(T.translation().x(), 0.0, 1e-9);
  EXPECT_NEAR(T.translation().y(), 20.0, 1e-9);
  EXPECT_NEAR(T.translation().z(), 1045.0, 1e-9);
}

TEST(SimKinematicsTest, RoundTripBelowMicronAndMicroradianInEveryConfiguration) {
  const ArmKinematics arm(StaubliTx60());
  Rng rng(20240603);
  std::array<int, kNumConfigurations> per_configuration{};
  double max_position_error_mm = 0.0;
  double max_rotation_error_rad = 0.0;
  int poses = 0;
  while (poses < 10000) {
    const JointVector q = RandomJoints(rng, arm.limits());
    // Reachable and away from singularities, where the configuration is well defined.
    const double t3 = q[2] + arm.spec().dh[2].theta_offset_rad;
    const double t2 = q[1] + arm.spec().dh[1].theta_offset_rad;
    const double x = 290.0 * std::cos(t2) + 310.0 * std::sin(t2 + t3);
    if (std::abs(std::sin(q[4])) < 1e-3 || std::abs(std::cos(t3)) < 1e-3 || std::abs(x) < 1.0) {
      continue;
    }
    ++poses;
    const Eigen::Isometry3d T = arm.ForwardKinematics(q);
    std::array<IkSolution, 8> solutions;
    const int n = arm.SolveAll(T, solutions);
    ASSERT_EQ(n, kNumConfigurations) << "q = " << q.transpose();
    bool found_original = false;
    int configurations_seen = 0;
    for (int i = 0; i < n; ++i) {
      const Eigen::Isometry3d T_solution = arm.ForwardKinematics(solutions[i].joints);
      max_position_error_mm =
          std::max(max_position_error_mm, (T_solution.translation() - T.translation()).norm());
      max_rotation_error_rad = std::max(max_rotation_error_rad, RotationError(T_solution, T));
      configurations_seen |= 1 << solutions[i].configuration;
      if (solutions[i].configuration == arm.ConfigurationOf(q) &&
          JointDistance(solutions[i].joints, q) < 1e-6) {
        found_original = true;
      }
    }
    EXPECT_EQ(configurations_seen, 0xFF) << "q = " << q.transpose();
    EXPECT_TRUE(found_original) << "q = " << q.transpose();
    ++per_configuration[arm.ConfigurationOf(q)];

    // The configuration choice nearest to the current joints gives back the original joints.
    const ReachabilityResult nearest = arm.SolveNearest(T, q);
    ASSERT_TRUE(nearest.reachable) << nearest.message;
    EXPECT_LT((nearest.joints - q).cwiseAbs().maxCoeff(), 1e-6);
  }
  EXPECT_LT(max_position_error_mm, 1e-6);
  EXPECT_LT(max_rotation_error_rad, 1e-6);
  for (int c = 0; c < kNumConfigurations; ++c) {
    EXPECT_GT(per_configuration[c], 500) << "configuration " << c << " barely sampled";
  }
  RecordProperty("max_position_error_mm", std::to_string(max_position_error_mm));
  RecordProperty("max_rotation_error_rad", std::to_string(max_rotation_error_rad));
  std::printf("round trip over %d poses x 8 configurations: max %.3g mm, %.3g rad\n", poses,
              max_position_error_mm, max_rotation_error_rad);
}

TEST(SimKinematicsTest, WristSingularityStillSolves) {
  const ArmKinematics arm(StaubliTx60());
  JointVector q;
  q << 0.3, 0.2, 1.2, 0.7, 0.0, -0.4;  // q5 = 0: only q4 + q6 is defined
  const ReachabilityResult result = arm.SolveNearest(arm.ForwardKinematics(q), q);
  ASSERT_TRUE(result.reachable) << result.message;
  const Eigen::Isometry3d T = arm.ForwardKinematics(result.joints);
  EXPECT_LT((T.translation() - arm.ForwardKinematics(q).translation()).norm(), 1e-9);
  EXPECT_NEAR(result.joints[3] + result.joints[5], q[3] + q[5], 1e-9);
}

class SimReachabilityTest : public ::testing::Test {
 protected:
  SimReachabilityTest() : arm_(testing::DefaultSettings()) {}
  testing::ActiveArm arm_;
};

TEST_F(SimReachabilityTest, UnreachablePoseIsRejectedWithReasonAndTheRobotDoesNotMove) {
  SimRobot& robot = arm_.robot;
  const Pose far = testing::PointingDown(1200.0, 0.0, 400.0);
  const ReachabilityResult result = robot.CheckReachable(far);
  EXPECT_FALSE(result.reachable);
  EXPECT_EQ(result.reason, DriverErrorReason::kOutOfReach);
  EXPECT_THAT(result.message, HasSubstr("target out of reach: wrist centre (1200.0, 0.0, 470.0)"));
  EXPECT_THAT(result.message, HasSubstr("reachable 20.0 to 600.0 mm"));
  EXPECT_TRUE(robot.InverseKinematics(far).empty());

  const RobotState before = robot.ReadState();
  for (const auto& move : std::vector<std::function<void()>>{
           [&] { robot.MoveLinear(far, CartesianMotion{}); },
           [&] { robot.MoveJointsToPose(far, JointMotion{}); },
           [&] { robot.MovePath(std::vector<Pose>{far}, PathMotion{}); }}) {
    try {
      move();
      ADD_FAILURE() << "unreachable target accepted";
    } catch (const DriverError& e) {
      EXPECT_EQ(e.reason(), DriverErrorReason::kOutOfReach);
      EXPECT_THAT(e.what(), HasSubstr("out of reach"));
    }
  }
  arm_.clock.StepCycles(50);
  const RobotState after = robot.ReadState();
  EXPECT_EQ(after.joints, before.joints);
  EXPECT_EQ(after.mode, RobotMode::kIdle);
  EXPECT_EQ(after.motion_id, 0u);
}

TEST_F(SimReachabilityTest, JointTargetOutsideLimitsNamesTheJointAndItsValues) {
  JointVector target;
  target << 0.0, 0.0, DegToRad(150.0), 0.0, DegToRad(90.0), 0.0;
  try {
    arm_.robot.MoveJoints(target, JointMotion{});
    FAIL() << "joint limit violation accepted";
  } catch (const DriverError& e) {
    EXPECT_EQ(e.reason(), DriverErrorReason::kJointLimit);
    EXPECT_EQ(e.joint_index(), 2);
    EXPECT_THAT(e.what(), HasSubstr("joint 3 at 2.6180 rad (150.00 deg) is outside its range "
                                    "[-2.4871, 2.4871] rad ([-142.50, 142.50] deg)"));
  }
  const ReachabilityResult check = arm_.robot.CheckJoints(target);
  EXPECT_FALSE(check.reachable);
  EXPECT_EQ(check.joint_index, 2);
}

TEST_F(SimReachabilityTest, PoseReachableOnlyOutsideJointLimitsIsRejectedAsJointLimit) {
  // Poses of joints beyond the J2/J3/J5 limits: some have no configuration within the limits.
  const ArmKinematics& kinematics = arm_.robot.nominal_kinematics();
  Rng rng(7);
  int found = 0;
  for (int i = 0; i < 2000 && found < 5; ++i) {
    JointVector q = RandomJoints(rng, kinematics.limits());
    q[1] = rng.Uniform(DegToRad(130.0), DegToRad(175.0)) * (rng.Uniform() < 0.5 ? -1.0 : 1.0);
    const Pose pose = Pose::FromIsometry(kinematics.ForwardKinematics(q));
    const ReachabilityResult result = arm_.robot.CheckReachable(pose);
    if (result.reachable) continue;
    ++found;
    EXPECT_EQ(result.reason, DriverErrorReason::kJointLimit);
    EXPECT_GE(result.joint_index, 0);
    EXPECT_THAT(result.message, HasSubstr("configurations violate joint limits; nearest: joint"));
    EXPECT_THROW(arm_.robot.MoveJointsToPose(pose, JointMotion{}), DriverError);
  }
  EXPECT_GE(found, 5);
}

TEST_F(SimReachabilityTest, LinearPathThroughWristSingularityIsRejected) {
  SimRobot& robot = arm_.robot;
  const ArmKinematics& kinematics = robot.nominal_kinematics();
  // Tilted 1 deg one way, then the other: the straight line passes through q5 = 0 where q4 must
  // turn half a revolution at once.
  JointVector a, b;
  a << 0.0, 0.0, DegToRad(90.0), DegToRad(90.0), DegToRad(1.0), DegToRad(-90.0);
  b << 0.0, 0.0, DegToRad(90.0), DegToRad(-90.0), DegToRad(1.0), DegToRad(90.0);
  robot.MoveJoints(a, JointMotion{});
  ASSERT_TRUE(robot.WaitMotionDone(std::chrono::seconds(10)));
  const Pose target = Pose::FromIsometry(kinematics.ForwardKinematics(b));
  try {
    robot.MoveLinear(target, CartesianMotion{});
    FAIL() << "path through a singularity accepted";
  } catch (const DriverError& e) {
    EXPECT_EQ(e.reason(), DriverErrorReason::kSingular);
    EXPECT_EQ(e.joint_index(), 3);
    EXPECT_THAT(e.what(), HasSubstr("near a singularity"));
  }
  EXPECT_EQ(robot.ReadState().mode, RobotMode::kIdle);
}

}  // namespace
}  // namespace cellsrv::sim
