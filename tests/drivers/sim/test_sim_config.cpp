// The documented mock cell configuration (deploy/mock-cell.toml) and its reader.

#include <limits>
#include <string>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "cellsrv/drivers/sim/mock_cell.h"
#include "cellsrv/drivers/units.h"

namespace cellsrv::sim {
namespace {

using ::testing::HasSubstr;

TEST(SimConfigTest, DeployedFileHoldsTheDocumentedDefaults) {
  const MockCellConfig config = LoadMockCellConfig(CELL_MOCK_CELL_TOML);
  const SimRobotSettings defaults;
  const SimRobotSettings& r = config.robot;
  EXPECT_EQ(config.seed, MockCellConfig().seed);
  EXPECT_EQ(r.seed, config.seed);
  EXPECT_EQ(config.real_time_factor, 1.0);
  EXPECT_EQ(r.id, defaults.id);
  EXPECT_EQ(r.initial_joints, defaults.initial_joints);
  EXPECT_EQ(r.kinematic_errors.link_length_sigma_mm,
            defaults.kinematic_errors.link_length_sigma_mm);
  EXPECT_EQ(r.kinematic_errors.twist_sigma_rad, defaults.kinematic_errors.twist_sigma_rad);
  EXPECT_EQ(r.kinematic_errors.joint_zero_sigma_rad,
            defaults.kinematic_errors.joint_zero_sigma_rad);
  EXPECT_LT(
      (r.kinematic_errors.compliance_rad_per_nm - defaults.kinematic_errors.compliance_rad_per_nm)
          .cwiseAbs()
          .maxCoeff(),
      1e-18);
  EXPECT_EQ(r.kinematic_errors.payload_mass_kg, defaults.kinematic_errors.payload_mass_kg);
  EXPECT_EQ(r.repeatability.rp_mm, 0.02);
  EXPECT_EQ(r.repeatability.settle_time_constant_s, defaults.repeatability.settle_time_constant_s);
  EXPECT_EQ(r.servo.lag_s, defaults.servo.lag_s);
  EXPECT_EQ(r.servo.vibration_frequency_hz, defaults.servo.vibration_frequency_hz);
  EXPECT_EQ(r.servo.vibration_damping_ratio, defaults.servo.vibration_damping_ratio);
  EXPECT_EQ(r.latch_link.min_latency_s, 0.2);
  EXPECT_EQ(r.latch_link.max_latency_s, 0.3);
  EXPECT_EQ(r.latch_link.spike_latency_s, 1.0);
  EXPECT_EQ(r.latch_link.spike_probability, defaults.latch_link.spike_probability);
  EXPECT_EQ(r.jog.max_tcp_speed_mm_per_s, 250.0);
  EXPECT_EQ(r.jog.max_angular_speed_rad_per_s, defaults.jog.max_angular_speed_rad_per_s);
  EXPECT_EQ(r.jog.angular_accel_rad_per_s2, defaults.jog.angular_accel_rad_per_s2);
  EXPECT_EQ(r.stop_and_look_s, 0.5);
  EXPECT_EQ(r.stop_decel_mm_per_s2, defaults.stop_decel_mm_per_s2);
  EXPECT_EQ(r.stop_decel_rad_per_s2, defaults.stop_decel_rad_per_s2);
  EXPECT_EQ(r.max_tcp_speed_mm_per_s, defaults.max_tcp_speed_mm_per_s);
  // The tool drawing is a straight 150 mm needle; the true one is bent and offset by a seeded
  // error of the documented size (MockCell applies it, see test_mock_cell_config).
  const MockCellConfig code_defaults;
  EXPECT_EQ(config.nominal_T_wrist_tool.position_mm, Eigen::Vector3d(0.0, 0.0, 150.0));
  EXPECT_EQ(config.nominal_T_wrist_tool.position_mm,
            code_defaults.nominal_T_wrist_tool.position_mm);
  EXPECT_LT(config.nominal_T_wrist_tool.orientation.angularDistance(Eigen::Quaterniond::Identity()),
            1e-15);
  EXPECT_DOUBLE_EQ(config.tool_mounting_error.rotation_error_rad, DegToRad(0.5));
  EXPECT_EQ(config.tool_mounting_error.rotation_error_rad,
            code_defaults.tool_mounting_error.rotation_error_rad);
  EXPECT_EQ(config.tool_mounting_error.translation_error_mm, 1.5);
  EXPECT_EQ(config.tool_mounting_error.translation_error_mm,
            code_defaults.tool_mounting_error.translation_error_mm);
  EXPECT_FALSE(config.tool_mounting_seed.has_value());
}

TEST(SimConfigTest, MissingKeysTakeDefaultsAndValuesAreConverted) {
  const MockCellConfig config = ParseMockCellConfig(R"(
[cell]
seed = 9
[robot.kinematic_errors]
twist_sigma_deg = 0.0
link_length_sigma_mm = 0
[robot.physical_tool.mounting]
position_mm = [0, 0, 100]
rpy_deg = [0, 0, 90]
translation_error_mm = 0.25
seed = 77
)");
  EXPECT_EQ(config.seed, 9u);
  EXPECT_EQ(config.robot.kinematic_errors.twist_sigma_rad, 0.0);
  EXPECT_EQ(config.robot.kinematic_errors.link_length_sigma_mm, 0.0);
  EXPECT_EQ(config.robot.repeatability.rp_mm, 0.02);
  const Eigen::Vector3d x = config.nominal_T_wrist_tool.orientation * Eigen::Vector3d::UnitX();
  EXPECT_LT((x - Eigen::Vector3d::UnitY()).norm(), 1e-12);
  EXPECT_EQ(config.nominal_T_wrist_tool.position_mm, Eigen::Vector3d(0, 0, 100));
  EXPECT_EQ(config.tool_mounting_error.translation_error_mm, 0.25);
  EXPECT_EQ(config.tool_mounting_error.rotation_error_rad,
            MockCellConfig().tool_mounting_error.rotation_error_rad);
  EXPECT_EQ(config.tool_mounting_seed, std::optional<std::uint64_t>(77));
}

TEST(SimConfigTest, TheClockRunsAsFastAsPossibleWithInf) {
  // deploy/mock-cell.toml documents inf for the clock.
  EXPECT_EQ(ParseMockCellConfig("[clock]\nreal_time_factor = inf\n", "test.toml").real_time_factor,
            std::numeric_limits<double>::infinity());
  EXPECT_EQ(ParseMockCellConfig("[clock]\nreal_time_factor = 20\n", "test.toml").real_time_factor,
            20.0);
}

std::string ErrorOf(const std::string& toml) {
  try {
    ParseMockCellConfig(toml, "test.toml");
  } catch (const DriverError& e) {
    EXPECT_EQ(e.reason(), DriverErrorReason::kConfiguration);
    return e.what();
  }
  ADD_FAILURE() << "accepted: " << toml;
  return "";
}

TEST(SimConfigTest, TyposWrongTypesAndInvalidValuesAreRejectedWithTheKey) {
  EXPECT_THAT(ErrorOf("[robot.servo]\nlag_ss = 0.1\n"),
              HasSubstr("test.toml: robot.servo.lag_ss: unknown key"));
  EXPECT_THAT(ErrorOf("[robot]\nspeed = 1\n"), HasSubstr("robot.speed: unknown key"));
  EXPECT_THAT(ErrorOf("[robot.servo]\nlag_s = \"fast\"\n"),
              HasSubstr("robot.servo.lag_s: must be a number"));
  EXPECT_THAT(ErrorOf("[robot]\ninitial_joints_deg = [0, 0, 90]\n"),
              HasSubstr("robot.initial_joints_deg: must be an array of 6 numbers"));
  EXPECT_THAT(ErrorOf("[robot.latch_link]\nmin_latency_s = 0.5\nmax_latency_s = 0.3\n"),
              HasSubstr("min_latency_s <= max_latency_s"));
  EXPECT_THAT(ErrorOf("[robot.kinematic_errors]\ncompliance_urad_per_nm = [1, 0, 0, 0, 0, 0]\n"),
              HasSubstr("compliance of joint 1 must be 0"));
  EXPECT_THAT(ErrorOf("[cell]\nseed = -3\n"), HasSubstr("cell.seed: must be an integer >= 0"));
  EXPECT_THAT(ErrorOf("[clock]\nreal_time_factor = nan\n"),
              HasSubstr("clock.real_time_factor: must be a number or inf"));
  EXPECT_THAT(ErrorOf("[clock]\nreal_time_factor = -inf\n"),
              HasSubstr("clock.real_time_factor: must be > 0"));
  EXPECT_THAT(ErrorOf("[clock]\nreal_time_factor = 0\n"),
              HasSubstr("clock.real_time_factor: must be > 0"));
  EXPECT_THAT(ErrorOf("[cell\nseed = 1\n"), HasSubstr("test.toml"));
  EXPECT_THAT(ErrorOf("[robot]\ninitial_joints_deg = [0, 0, 170, 0, 90, 0]\n"),
              HasSubstr("initial_joints: joint 3"));
}

TEST(SimConfigTest, MissingFileIsAConfigurationError) {
  try {
    LoadMockCellConfig("/nonexistent/mock-cell.toml");
    FAIL();
  } catch (const DriverError& e) {
    EXPECT_EQ(e.reason(), DriverErrorReason::kConfiguration);
    EXPECT_THAT(e.what(), HasSubstr("cannot read mock cell configuration"));
  }
}

TEST(SimConfigTest, MockCellBuildsTheArmFromTheFile) {
  MockCell cell(LoadMockCellConfig(CELL_MOCK_CELL_TOML));
  EXPECT_EQ(cell.robot().id(), "robot");
  EXPECT_EQ(cell.robot().type(), "robot");
  EXPECT_EQ(cell.robot().model(), "Staubli TX60 (simulated)");
  EXPECT_EQ(cell.robot().state(), Lifecycle::kUnconfigured);
  cell.clock().StepCycles(3);
  cell.robot().Configure();
  EXPECT_EQ(cell.robot().ReadState().sequence, 3u);
}

}  // namespace
}  // namespace cellsrv::sim
