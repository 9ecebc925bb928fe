// The whole mock cell (deploy/mock-cell.toml) scanning the default part's edge during a linear
// move: every free-running profile gets exactly one latched pose with its sequence number, and
// the profiles placed with the latched (nominal) poses land on the true surface to the arm's
// absolute accuracy, or to the sensor noise when the arm's errors are off.

#include <chrono>
#include <cmath>
#include <cstdio>
#include <optional>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "mock_cell_test_util.h"

namespace cellsrv::sim {
namespace {

using testing::LaserOverFeature;
using testing::Quantile;
using testing::SceneDistance;

struct Sweep {
  std::vector<Profile> profiles;
  std::vector<LatchedPose> latched;
};

// Sweeps the laser 20 mm along the edge of the default part (a quarter along its feature curve,
// where it is nearly straight) at 20 mm/s with the scanner free-running at 200 Hz, then waits
// for the last latched poses to arrive over the link.
Sweep SweepOverTheEdge(MockCell& cell) {
  SimRobot& robot = cell.robot();
  SimProfileScanner& scanner = cell.scanner();
  robot.Configure();
  robot.Activate();
  scanner.Configure();
  scanner.Activate();
  const std::vector<Eigen::Vector3d> curve = cell.Truth().feature_curves_world().at(0);
  const std::size_t i = curve.size() / 4;
  const Eigen::Isometry3d T_base_world = cell.config().T_world_base.inverse();
  robot.SetTool(cell.config().scanner.nominal_T_wrist_laser);
  robot.MoveJointsToPose(
      Pose::FromIsometry(T_base_world * LaserOverFeature(curve, i, 105.0, -10.0)), JointMotion{});
  EXPECT_TRUE(robot.WaitMotionDone(std::chrono::seconds(30)));
  EXPECT_EQ(robot.ReadState().motion_status, MotionStatus::kCompleted);

  scanner.StartFreeRunning(200.0);
  CartesianMotion motion;
  motion.speed_mm_per_s = 20.0;
  robot.MoveLinear(Pose::FromIsometry(T_base_world * LaserOverFeature(curve, i, 105.0, 10.0)),
                   motion);
  EXPECT_TRUE(robot.WaitMotionDone(std::chrono::seconds(30)));
  scanner.StopFreeRunning();
  // Latched poses arrive 0.2 to 0.3 s late, 1 s on a latency spike.
  cell.clock().SleepFor(std::chrono::milliseconds(1500));
  Sweep sweep;
  sweep.profiles = scanner.ReadProfiles(100000);
  sweep.latched = robot.ReadLatchedPoses();
  return sweep;
}

struct Residuals {
  std::vector<double> distances_mm;
  std::size_t on_part = 0;  // points above the table top by more than 1 mm
};

// Every valid point placed in the world with T_world_base * latched T_base_wrist * TRUE
// T_wrist_laser, and its distance to the true surface.
Residuals PlaceWithLatchedPoses(MockCell& cell, const Sweep& sweep) {
  const SceneDistance distance(cell.scene(), cell.Truth().part_object_id());
  Residuals r;
  for (std::size_t k = 0; k < sweep.profiles.size(); ++k) {
    const Profile& profile = sweep.profiles[k];
    const Eigen::Isometry3d T_world_laser = cell.Truth().T_world_base() *
                                            sweep.latched[k].T_base_wrist.ToIsometry() *
                                            cell.Truth().T_wrist_laser();
    for (std::size_t j = 0; j < profile.size(); ++j) {
      if (!profile.valid[j]) continue;
      const Eigen::Vector3d p =
          T_world_laser * Eigen::Vector3d(0.0, profile.points_mm[j].x(), profile.points_mm[j].y());
      r.distances_mm.push_back(distance(p));
      r.on_part += p.z() > cell.scene().table().height_mm + 1.0;
    }
  }
  return r;
}

double Rms(const std::vector<double>& v) {
  double sum = 0.0;
  for (const double x : v) sum += x * x;
  return std::sqrt(sum / static_cast<double>(v.size()));
}

void ExpectOneLatchedPosePerProfileInOrder(const Sweep& sweep) {
  // 20 mm at 20 mm/s plus the ramps: a bit over one second at 200 Hz.
  ASSERT_GE(sweep.profiles.size(), 200u);
  ASSERT_LE(sweep.profiles.size(), 260u);
  ASSERT_EQ(sweep.latched.size(), sweep.profiles.size());
  for (std::size_t k = 0; k < sweep.profiles.size(); ++k) {
    EXPECT_EQ(sweep.profiles[k].sequence, k + 1);
    EXPECT_EQ(sweep.latched[k].sequence, sweep.profiles[k].sequence);
    EXPECT_EQ(sweep.latched[k].time, sweep.profiles[k].mid_exposure());
    if (k > 0) {
      EXPECT_EQ(sweep.profiles[k].exposure_start - sweep.profiles[k - 1].exposure_start,
                std::chrono::milliseconds(5));
    }
  }
}

TEST(MockCellScanningTest, WithArmErrorsOffAndExactMountingTheProfilesLieOnThePart) {
  MockCellConfig config = LoadMockCellConfig(CELL_MOCK_CELL_TOML);
  KinematicErrorSettings& errors = config.robot.kinematic_errors;
  errors.link_length_sigma_mm = 0.0;
  errors.twist_sigma_rad = 0.0;
  errors.joint_zero_sigma_rad = 0.0;
  errors.compliance_rad_per_nm.setZero();
  config.robot.servo.vibration_gain = 0.0;  // the encoders cannot see link vibration
  config.scanner.mounting_error = MountingError{0.0, 0.0};
  config.scanner.settings.model.spike_fraction = 0.0;  // spikes are far off by design
  MockCell cell(config);
  const Sweep sweep = SweepOverTheEdge(cell);
  ExpectOneLatchedPosePerProfileInOrder(sweep);

  const Residuals r = PlaceWithLatchedPoses(cell, sweep);
  ASSERT_GT(r.distances_mm.size(), 500u * sweep.profiles.size());
  EXPECT_GT(r.on_part, r.distances_mm.size() / 4) << "the sweep must cover the part's top";
  const double rms = Rms(r.distances_mm);
  const double p99 = Quantile(r.distances_mm, 0.99);
  std::printf("errors off: %zu profiles, %zu points, RMS %.4f mm, p99 %.4f mm, max %.4f mm\n",
              sweep.profiles.size(), r.distances_mm.size(), rms, p99,
              Quantile(r.distances_mm, 1.0));
  // Range noise 0.03 mm along z, repeatability 0.02 mm RP: well under 0.1 mm.
  EXPECT_LT(rms, 0.05);
  EXPECT_LT(p99, 0.1);
}

TEST(MockCellScanningTest, WithTheDefaultArmTheProfilesMissByTheAbsoluteError) {
  MockCell cell(LoadMockCellConfig(CELL_MOCK_CELL_TOML));
  const Sweep sweep = SweepOverTheEdge(cell);
  ExpectOneLatchedPosePerProfileInOrder(sweep);

  const Residuals r = PlaceWithLatchedPoses(cell, sweep);
  ASSERT_GT(r.distances_mm.size(), 500u * sweep.profiles.size());
  // The arm's absolute error at the latched joints: how far the nominal and the true static arm
  // put a point of the laser fan (across its width, mid-range).
  double arm_error_mm = 0.0;
  for (const LatchedPose& latched : sweep.latched) {
    const Eigen::Isometry3d T_true =
        cell.robot().Truth().TrueForwardKinematics(latched.joints).ToIsometry();
    const Eigen::Isometry3d T_nominal = latched.T_base_wrist.ToIsometry();
    for (const double y : {-20.0, 0.0, 20.0}) {
      const Eigen::Vector3d p = cell.Truth().T_wrist_laser() * Eigen::Vector3d(0.0, y, 105.0);
      arm_error_mm = std::max(arm_error_mm, (T_true * p - T_nominal * p).norm());
    }
  }
  const double median = Quantile(r.distances_mm, 0.5);
  const double p95 = Quantile(r.distances_mm, 0.95);
  std::printf("default arm: %zu points, median %.4f mm, p95 %.4f mm, arm error %.4f mm\n",
              r.distances_mm.size(), median, p95, arm_error_mm);
  // The nominal poses are off by the arm's absolute error (about 0.5 mm): the points miss the
  // surface by clearly more than the sensor noise, and by no more than that error (the part of
  // it along the surface normal) plus noise and repeatability.
  EXPECT_GT(arm_error_mm, 0.2);
  EXPECT_LT(arm_error_mm, 1.5);
  EXPECT_GT(median, 0.1);
  EXPECT_LT(p95, arm_error_mm + 0.1);
}

// The tool placed with its tip on the feature truth at curve[i], pointing straight down, its x
// (the direction of travel) along the feature's plan tangent there.
Eigen::Isometry3d ToolOnFeature(const std::vector<Eigen::Vector3d>& curve, std::size_t i) {
  Eigen::Vector3d tangent = curve[i + 10] - curve[i - 10];  // 2 mm of curve
  tangent.z() = 0.0;
  tangent.normalize();
  const Eigen::Vector3d z = -Eigen::Vector3d::UnitZ();
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear().col(0) = tangent;
  T.linear().col(1) = z.cross(tangent);
  T.linear().col(2) = z;
  T.translation() = curve[i];
  return T;
}

// Where the laser plane (laser x = 0) crosses the feature curve after index i, interpolated.
std::optional<Eigen::Vector3d> LaserPlaneCrossing(const std::vector<Eigen::Vector3d>& curve,
                                                  std::size_t i,
                                                  const Eigen::Isometry3d& T_world_laser) {
  const Eigen::Isometry3d T_laser_world = T_world_laser.inverse();
  for (std::size_t j = i + 1; j < curve.size(); ++j) {
    const double a = (T_laser_world * curve[j - 1]).x(), b = (T_laser_world * curve[j]).x();
    if (a < 0.0 && b >= 0.0) return curve[j - 1] + (a / (a - b)) * (curve[j] - curve[j - 1]);
  }
  return std::nullopt;
}

// The default scanner mounting is a seam-tracking one. With the tool tip on the default part's
// feature and the tool along the feature's direction of travel, the laser line crosses the
// feature about 20 mm ahead of the tip and the profile has valid points on the feature there,
// and the tip's working point lies within the measuring range: so while the tool follows the
// feature, the laser sees the feature it is about to reach and can measure the tracking error.
// Checked with the drawings (exactly 20 mm) and with the true, misaligned mountings.
TEST(MockCellScanningTest, WithTheTipOnTheFeatureTheLaserMeasuresItTwentyMillimetresAhead) {
  MockCell cell(LoadMockCellConfig(CELL_MOCK_CELL_TOML));
  const MockCell::GroundTruth truth = cell.Truth();
  const std::vector<Eigen::Vector3d> curve = truth.feature_curves_world().at(0);
  const ScannerInfo info = cell.scanner().info();
  const Eigen::Isometry3d T_base_world = truth.T_world_base().inverse();
  struct Mounting {
    const char* name;
    Eigen::Isometry3d T_wrist_tool, T_wrist_laser;
    double lookahead_tolerance_mm;
  };
  const std::vector<Mounting> mountings = {
      {"drawings", cell.config().nominal_T_wrist_tool.ToIsometry(),
       cell.config().scanner.nominal_T_wrist_laser.ToIsometry(), 1e-6},
      // The laser is off its drawing by 3 mm and 1 deg (1.8 mm at 105 mm), the tool by 2.8 mm.
      {"true mountings", truth.T_wrist_tool(), truth.T_wrist_laser(), 8.0},
  };
  cell.robot().Configure();
  std::uint64_t sequence = 0;
  for (const Mounting& m : mountings) {
    // A quarter along the curve, the tight bend in the middle, three quarters along.
    for (const double fraction : {0.25, 0.5, 0.75}) {
      SCOPED_TRACE(std::string(m.name) + " at " + std::to_string(fraction));
      const auto i = static_cast<std::size_t>(fraction * static_cast<double>(curve.size() - 1));
      const Eigen::Isometry3d T_world_tool = ToolOnFeature(curve, i);
      const Eigen::Isometry3d T_world_wrist = T_world_tool * m.T_wrist_tool.inverse();
      const Eigen::Isometry3d T_world_laser = T_world_wrist * m.T_wrist_laser;
      // The arm can hold that pose.
      EXPECT_TRUE(
          cell.robot().CheckReachable(Pose::FromIsometry(T_base_world * T_world_wrist)).reachable);
      // The tip's working point is within the measuring range.
      const Eigen::Vector3d tip_laser = T_world_laser.inverse() * T_world_tool.translation();
      EXPECT_GE(tip_laser.z(), info.z_min_mm);
      EXPECT_LE(tip_laser.z(), info.z_max_mm);
      // The laser line crosses the feature ahead of the tip, along the direction of travel.
      const std::optional<Eigen::Vector3d> crossing = LaserPlaneCrossing(curve, i, T_world_laser);
      ASSERT_TRUE(crossing.has_value());
      const Eigen::Vector3d ahead = T_world_tool.inverse() * *crossing;
      EXPECT_NEAR(ahead.x(), 20.0, m.lookahead_tolerance_mm);
      // ... and measures it there: valid points of the profile on the feature.
      const Profile profile = cell.scanner().model().Measure(T_world_laser, ++sequence);
      const Eigen::Vector3d c = T_world_laser.inverse() * *crossing;
      int on_feature = 0;
      for (std::size_t k = 0; k < profile.size(); ++k) {
        if (!profile.valid[k]) continue;
        on_feature += (profile.points_mm[k] - Eigen::Vector2d(c.y(), c.z())).norm() < 0.3;
      }
      std::printf(
          "%s, %.2f along the curve: tip at laser z %.1f mm; the line crosses the feature "
          "%.2f mm ahead (%.2f mm aside) at laser (y, z) = (%.1f, %.1f) mm; %d valid points "
          "within 0.3 mm of it, %zu in the profile\n",
          m.name, fraction, tip_laser.z(), ahead.x(), ahead.y(), c.y(), c.z(), on_feature,
          profile.num_valid());
      EXPECT_GE(on_feature, 10);
    }
  }
}

}  // namespace
}  // namespace cellsrv::sim
