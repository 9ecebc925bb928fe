// The mock arm is inaccurate but repeatable, as a real one: absolute accuracy (true vs nominal
// flange) about 0.5 mm RMS over the workspace, repeatability (ISO 9283 RP) about 0.02 mm.

#include <cmath>
#include <vector>

#include <gtest/gtest.h>

#include "cellsrv/drivers/sim/rng.h"
#include "sim_test_util.h"

namespace cellsrv::sim {
namespace {

using testing::ActiveArm;
using testing::PointingDown;

// Grid over the working volume in front of the robot, tool pointing down, yaw varying
// (7 x 7 x 5 points, the reachable ones count).
std::vector<Pose> WorkspaceGrid() {
  std::vector<Pose> grid;
  for (int ix = 0; ix < 7; ++ix) {
    for (int iy = 0; iy < 7; ++iy) {
      for (int iz = 0; iz < 5; ++iz) {
        grid.push_back(PointingDown(260.0 + 45.0 * ix, -225.0 + 75.0 * iy, 200.0 + 90.0 * iz,
                                    0.3 * (ix - iy)));
      }
    }
  }
  return grid;
}

// RMS over the grid of |true - nominal| flange position at the same joints, and the maximum.
struct AccuracyFigures {
  int poses = 0;
  double rms_mm = 0.0;
  double max_mm = 0.0;
};

AccuracyFigures MeasureAccuracy(const SimRobotSettings& settings) {
  SimClock clock;
  SimRobot robot(settings, clock);
  robot.Configure();
  AccuracyFigures figures;
  double sum = 0.0;
  for (const Pose& pose : WorkspaceGrid()) {
    const ReachabilityResult ik = robot.CheckReachable(pose);
    if (!ik.reachable) continue;
    const Eigen::Vector3d nominal =
        robot.nominal_kinematics().ForwardKinematics(ik.joints).translation();
    const Eigen::Vector3d truth = robot.Truth().TrueForwardKinematics(ik.joints).position_mm;
    const double error = (truth - nominal).norm();
    sum += error * error;
    figures.max_mm = std::max(figures.max_mm, error);
    ++figures.poses;
  }
  figures.rms_mm = std::sqrt(sum / figures.poses);
  return figures;
}

TEST(SimAccuracyTest, AbsoluteAccuracyIsAboutHalfAMillimetreWithDefaults) {
  const MockCellConfig config = LoadMockCellConfig(CELL_MOCK_CELL_TOML);
  const AccuracyFigures figures = MeasureAccuracy(config.robot);
  std::printf("absolute accuracy over %d poses: %.3f mm RMS, %.3f mm max\n", figures.poses,
              figures.rms_mm, figures.max_mm);
  EXPECT_GE(figures.poses, 200);
  EXPECT_GE(figures.rms_mm, 0.3);
  EXPECT_LE(figures.rms_mm, 0.7);
}

TEST(SimAccuracyTest, AccuracyStaysInRangeForMostSeeds) {
  // The default is not a lucky seed: the error magnitudes themselves give about 0.5 mm.
  int in_range = 0;
  double sum = 0.0;
  for (std::uint64_t seed = 100; seed < 120; ++seed) {
    const AccuracyFigures figures = MeasureAccuracy(testing::DefaultSettings(seed));
    sum += figures.rms_mm;
    if (figures.rms_mm >= 0.3 && figures.rms_mm <= 0.7) ++in_range;
  }
  std::printf("20 seeds: mean RMS %.3f mm, %d in [0.3, 0.7]\n", sum / 20.0, in_range);
  EXPECT_NEAR(sum / 20.0, 0.5, 0.12);
  EXPECT_GE(in_range, 12);
}

TEST(SimAccuracyTest, ErrorsOffMakeTrueAndNominalIdentical) {
  SimRobotSettings settings = testing::DefaultSettings();
  settings.kinematic_errors.link_length_sigma_mm = 0.0;
  settings.kinematic_errors.twist_sigma_rad = 0.0;
  settings.kinematic_errors.joint_zero_sigma_rad = 0.0;
  settings.kinematic_errors.compliance_rad_per_nm.setZero();
  const AccuracyFigures figures = MeasureAccuracy(settings);
  EXPECT_GE(figures.poses, 200);
  EXPECT_EQ(figures.max_mm, 0.0);
}

TEST(SimAccuracyTest, ReportedPoseIsNominalWhileTheFlangeIsWhereTheTrueArmPutsIt) {
  ActiveArm arm(testing::DefaultSettings());
  arm.robot.MoveJointsToPose(PointingDown(450.0, 120.0, 250.0), JointMotion{});
  ASSERT_TRUE(arm.robot.WaitMotionDone(std::chrono::seconds(10)));
  arm.clock.SleepFor(std::chrono::seconds(2));  // vibration and settling decay
  const RobotState state = arm.robot.ReadState();
  const Eigen::Vector3d reported = state.T_base_wrist.position_mm;
  EXPECT_LT(
      (reported - arm.robot.nominal_kinematics().ForwardKinematics(state.joints).translation())
          .norm(),
      1e-9);
  const Eigen::Vector3d physical = arm.robot.Truth().T_base_wrist().position_mm;
  const Eigen::Vector3d true_static =
      arm.robot.Truth().TrueForwardKinematics(state.joints).position_mm;
  EXPECT_GT((physical - reported).norm(), 0.05);     // the inaccuracy the method works around
  EXPECT_LT((physical - true_static).norm(), 0.03);  // only the repeatability scatter
}

// ISO 9283 RP = mean(l) + 3 S_l, l_j = distance of attained position j to the barycentre.
double IsoRepeatability(const std::vector<Eigen::Vector3d>& positions) {
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (const auto& p : positions) mean += p;
  mean /= static_cast<double>(positions.size());
  std::vector<double> l;
  double l_mean = 0.0;
  for (const auto& p : positions) {
    l.push_back((p - mean).norm());
    l_mean += l.back();
  }
  l_mean /= static_cast<double>(l.size());
  double var = 0.0;
  for (double li : l) var += (li - l_mean) * (li - l_mean);
  const double s_l = std::sqrt(var / static_cast<double>(l.size() - 1));
  return l_mean + 3.0 * s_l;
}

struct RepeatabilityFigures {
  double rp_mm = 0.0;
  double reported_spread_mm = 0.0;  // of the controller's (nominal) flange positions
};

RepeatabilityFigures MeasureRepeatability(const SimRobotSettings& settings) {
  ActiveArm arm(settings);
  const Pose target = PointingDown(450.0, 50.0, 300.0);
  Rng rng(99);
  std::vector<Eigen::Vector3d> attained;
  std::vector<Eigen::Vector3d> reported;
  for (int i = 0; i < 30; ++i) {
    const Pose start = PointingDown(rng.Uniform(350.0, 550.0), rng.Uniform(-150.0, 250.0),
                                    rng.Uniform(200.0, 400.0), rng.Uniform(-0.5, 0.5));
    arm.robot.MoveJointsToPose(start, JointMotion{0.3, 0.5});
    EXPECT_TRUE(arm.robot.WaitMotionDone(std::chrono::seconds(10)));
    arm.robot.MoveJointsToPose(target, JointMotion{0.3, 0.5});
    EXPECT_TRUE(arm.robot.WaitMotionDone(std::chrono::seconds(10)));
    arm.clock.SleepFor(std::chrono::milliseconds(1500));  // ISO 9283: measure once settled
    attained.push_back(arm.robot.Truth().T_base_wrist().position_mm);
    reported.push_back(arm.robot.ReadState().T_base_wrist.position_mm);
  }
  RepeatabilityFigures figures;
  figures.rp_mm = IsoRepeatability(attained);
  for (const auto& p : reported) {
    figures.reported_spread_mm = std::max(figures.reported_spread_mm, (p - reported[0]).norm());
  }
  return figures;
}

TEST(SimAccuracyTest, RepeatabilityIsoRpIsTwoHundredthsWithDefaults) {
  const MockCellConfig config = LoadMockCellConfig(CELL_MOCK_CELL_TOML);
  const RepeatabilityFigures figures = MeasureRepeatability(config.robot);
  std::printf("ISO 9283 RP over 30 returns: %.4f mm (reported pose spread %.2g mm)\n",
              figures.rp_mm, figures.reported_spread_mm);
  EXPECT_GE(figures.rp_mm, 0.015);
  EXPECT_LE(figures.rp_mm, 0.025);
  // The encoder repeats exactly: the scatter is invisible to the controller.
  EXPECT_LT(figures.reported_spread_mm, 1e-6);
}

TEST(SimAccuracyTest, RepeatabilityOffReturnsExactly) {
  SimRobotSettings settings = testing::DefaultSettings();
  settings.repeatability.rp_mm = 0.0;
  EXPECT_LT(MeasureRepeatability(settings).rp_mm, 1e-3);  // residual ringing only
}

}  // namespace
}  // namespace cellsrv::sim
