// The scanner and camera drivers on the simulated clock: lifecycle, snapshot, free-running with
// the trigger output, faults.

#include <vector>

#include <gtest/gtest.h>

#include "cellsrv/drivers/sim/scene/sim_camera.h"
#include "cellsrv/drivers/sim/scene/sim_profile_scanner.h"
#include "cellsrv/drivers/sim/sim_clock.h"
#include "cellsrv/drivers/units.h"

namespace cellsrv::sim {
namespace {

Eigen::Isometry3d LaserOverTable(double x) {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = Eigen::AngleAxisd(kPi, Eigen::Vector3d::UnitX()).matrix();
  T.translation() = Eigen::Vector3d(x, 0, 100);
  return T;
}

TEST(SimProfileScannerTest, RefusesCommandsUnlessActive) {
  SimClock clock;
  Scene scene;
  SimProfileScanner scanner("scanner", clock, scene, {},
                            [](CellTime) { return LaserOverTable(400); });
  EXPECT_EQ(scanner.state(), Lifecycle::kUnconfigured);
  try {
    scanner.Snapshot();
    FAIL();
  } catch (const DriverError& e) {
    EXPECT_EQ(e.reason(), DriverErrorReason::kNotConfigured);
  }
  scanner.Configure();
  try {
    scanner.StartFreeRunning(1000);
    FAIL();
  } catch (const DriverError& e) {
    EXPECT_EQ(e.reason(), DriverErrorReason::kNotActive);
    EXPECT_NE(std::string(e.what()).find("INACTIVE"), std::string::npos) << e.what();
  }
  scanner.Activate();
  EXPECT_THROW(scanner.StartFreeRunning(5000), DriverError);  // above max_rate_hz
}

TEST(SimProfileScannerTest, FreeRunningTriggersTheLatchOncePerProfileInOrder) {
  SimClock clock;
  Scene scene;
  // The laser moves at 20 mm/s along x: the pose source is asked at mid-exposure.
  std::vector<CellTime> asked;
  SimProfileScanner scanner("scanner", clock, scene, {}, [&](CellTime t) {
    asked.push_back(t);
    return LaserOverTable(400 + 20.0 * ToSeconds(t));
  });
  clock.AddDevice(scanner);
  std::vector<ScannerTrigger> triggers;
  scanner.SetTriggerOutput([&](const ScannerTrigger& t) { triggers.push_back(t); });
  scanner.Configure();
  scanner.Activate();
  const Profile single = scanner.Snapshot();
  EXPECT_EQ(single.sequence, 1u);
  EXPECT_EQ(single.num_valid(), 1280u);
  scanner.StartFreeRunning(2000.0);
  const CellTime start = clock.now();
  ASSERT_TRUE(scanner.WaitForProfiles(2000, start + std::chrono::seconds(2)));
  scanner.StopFreeRunning();
  const std::vector<Profile> profiles = scanner.ReadProfiles(2000);
  ASSERT_EQ(profiles.size(), 2000u);
  ASSERT_GE(triggers.size(), 2001u);
  for (std::size_t i = 0; i < profiles.size(); ++i) {
    EXPECT_EQ(profiles[i].sequence, i + 2);
    EXPECT_EQ(triggers[i + 1].sequence, profiles[i].sequence);
    EXPECT_EQ(triggers[i + 1].time, profiles[i].mid_exposure());
    EXPECT_EQ(asked[i + 1], profiles[i].mid_exposure());
    if (i > 0) {
      EXPECT_EQ(profiles[i].exposure_start - profiles[i - 1].exposure_start,
                std::chrono::microseconds(500));
    }
  }
  // 2000 profiles at 2 kHz take one second of cell time (plus the last cycle).
  EXPECT_LE(clock.now() - start, std::chrono::milliseconds(1004));
  EXPECT_EQ(scanner.dropped_profiles(), 0u);
}

TEST(SimProfileScannerTest, DisconnectFaultsUntilReconnectedAndReset) {
  SimClock clock;
  Scene scene;
  SimProfileScanner scanner("scanner", clock, scene, {},
                            [](CellTime) { return LaserOverTable(400); });
  clock.AddDevice(scanner);
  scanner.Configure();
  scanner.Activate();
  scanner.InjectDropoutBurst(std::chrono::milliseconds(50));
  EXPECT_EQ(scanner.Snapshot().num_valid(), 0u);
  clock.StepCycles(20);
  EXPECT_EQ(scanner.Snapshot().num_valid(), 1280u);
  scanner.SetDisconnected(true);
  EXPECT_EQ(scanner.state(), Lifecycle::kFault);
  EXPECT_THROW(scanner.Snapshot(), DriverError);
  try {
    scanner.Reset();
    FAIL();
  } catch (const DriverError& e) {
    EXPECT_EQ(e.reason(), DriverErrorReason::kLinkLost);
  }
  scanner.SetDisconnected(false);
  scanner.Reset();
  scanner.Activate();
  EXPECT_EQ(scanner.Snapshot().num_valid(), 1280u);
}

TEST(SimCameraTest, GrabsTimestampedFramesAndChecksPtzLimits) {
  SimClock clock;
  SimCameraSettings settings;
  settings.T_world_head = LookAt({1000, 0, 300}, {600, 0, 250});
  Eigen::Isometry3d T_world_tool = Eigen::Isometry3d::Identity();
  T_world_tool.linear() = Eigen::AngleAxisd(kPi, Eigen::Vector3d::UnitX()).matrix();
  T_world_tool.translation() = Eigen::Vector3d(600, 0, 250);
  SimCamera camera("tool_camera_a", clock, nullptr, settings,
                   [&](CellTime) { return std::optional(T_world_tool); });
  camera.Configure();
  EXPECT_THROW(camera.Grab(), DriverError);
  camera.Activate();
  const CameraFrame a = camera.Grab();
  EXPECT_EQ(a.sequence, 1u);
  EXPECT_EQ(a.image.type(), CV_8UC1);
  EXPECT_EQ(a.image.cols, 1280);
  EXPECT_EQ(a.time, CellTime(std::chrono::milliseconds(5)));
  try {
    camera.SetPtz({0.0, 0.0, 20.0});
    FAIL();
  } catch (const DriverError& e) {
    EXPECT_NE(std::string(e.what()).find("zoom 20"), std::string::npos) << e.what();
  }
  camera.SetPtz({0.1, 0.05, 2.0});
  // The tip projects where the true (zoomed, panned) camera model says.
  const auto tip = camera.true_intrinsics().Project(camera.true_T_world_camera().inverse() *
                                                    T_world_tool.translation());
  ASSERT_TRUE(tip.has_value());
  const CameraFrame b = camera.Grab();
  const int u = static_cast<int>(tip->x()), v = static_cast<int>(tip->y()) - 5;
  ASSERT_TRUE(u >= 0 && v >= 0 && u < b.image.cols && v < b.image.rows);
  EXPECT_LT(b.image.at<std::uint8_t>(v, u), 100);  // the dark tool just above its tip
}

}  // namespace
}  // namespace cellsrv::sim
