// Determinism of the whole mock cell: the same configuration and seed, driven by the same
// scripted sequence (a move, a snapshot, a free-running sweep, a grab from every camera), give
// byte-identical profiles and images; another cell seed gives other ones.

#include <chrono>
#include <vector>

#include <gtest/gtest.h>

#include "mock_cell_test_util.h"

namespace cellsrv::sim {
namespace {

using testing::LaserOverFeature;
using testing::SameBytes;

struct Recording {
  std::vector<Profile> profiles;
  std::vector<LatchedPose> latched;
  std::vector<cv::Mat> images;
};

Recording RunScript(const MockCellConfig& config) {
  MockCell cell(config);
  SimRobot& robot = cell.robot();
  SimProfileScanner& scanner = cell.scanner();
  robot.Configure();
  robot.Activate();
  scanner.Configure();
  scanner.Activate();
  for (SimCamera* camera : cell.cameras()) {
    camera->Configure();
    camera->Activate();
  }
  const std::vector<Eigen::Vector3d> curve = cell.Truth().feature_curves_world().at(0);
  const std::size_t i = curve.size() / 2;  // the tight bend
  robot.SetTool(config.scanner.nominal_T_wrist_laser);
  robot.MoveJointsToPose(Pose::FromIsometry(LaserOverFeature(curve, i, 105.0, -4.0)),
                         JointMotion{});
  EXPECT_TRUE(robot.WaitMotionDone(std::chrono::seconds(30)));
  Recording r;
  r.profiles.push_back(scanner.Snapshot());
  scanner.StartFreeRunning(500.0);
  CartesianMotion motion;
  motion.speed_mm_per_s = 40.0;
  robot.MoveLinear(Pose::FromIsometry(LaserOverFeature(curve, i, 105.0, 4.0)), motion);
  EXPECT_TRUE(robot.WaitMotionDone(std::chrono::seconds(30)));
  scanner.StopFreeRunning();
  for (Profile& p : scanner.ReadProfiles(100000)) r.profiles.push_back(std::move(p));
  for (SimCamera* camera : cell.cameras()) r.images.push_back(camera->Grab().image);
  cell.clock().SleepFor(std::chrono::milliseconds(1500));
  r.latched = robot.ReadLatchedPoses();
  return r;
}

TEST(MockCellDeterminismTest, SameSeedGivesByteIdenticalProfilesAndImages) {
  const MockCellConfig config = LoadMockCellConfig(CELL_MOCK_CELL_TOML);
  const Recording a = RunScript(config);
  const Recording b = RunScript(config);
  ASSERT_GT(a.profiles.size(), 50u);
  ASSERT_EQ(a.profiles.size(), b.profiles.size());
  std::size_t valid = 0;
  for (std::size_t k = 0; k < a.profiles.size(); ++k) {
    EXPECT_TRUE(SameBytes(a.profiles[k], b.profiles[k])) << "profile " << k;
    valid += a.profiles[k].num_valid();
  }
  EXPECT_GT(valid, 100u * a.profiles.size());  // the script really scans the part
  ASSERT_EQ(a.latched.size(), a.profiles.size());
  EXPECT_EQ(a.latched, b.latched);
  ASSERT_EQ(a.images.size(), 3u);
  ASSERT_EQ(b.images.size(), 3u);
  for (std::size_t k = 0; k < a.images.size(); ++k) {
    EXPECT_TRUE(SameBytes(a.images[k], b.images[k])) << "image " << k;
  }
}

TEST(MockCellDeterminismTest, AnotherSeedGivesOtherProfilesAndImages) {
  MockCellConfig config = LoadMockCellConfig(CELL_MOCK_CELL_TOML);
  const Recording a = RunScript(config);
  config.seed += 1;
  config.robot.seed = config.seed;
  const Recording b = RunScript(config);
  ASSERT_FALSE(a.profiles.empty());
  ASSERT_FALSE(b.profiles.empty());
  EXPECT_FALSE(SameBytes(a.profiles[0], b.profiles[0]));
  for (std::size_t k = 0; k < 3; ++k) {
    EXPECT_FALSE(SameBytes(a.images[k], b.images[k])) << "image " << k;
  }
}

}  // namespace
}  // namespace cellsrv::sim
