// The mock cell's configuration (deploy/mock-cell.toml: scene, scanner, cameras, tool) and the
// MockCell built from it: defaults, rejected typos, the ground truth (including the seeded tool
// mounting), part placement, scanner faults, and the tool cameras seeing the physical tool where
// it truly is.

#include <chrono>
#include <cmath>
#include <limits>
#include <string>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "cellsrv/drivers/sim/rng.h"
#include "mock_cell_test_util.h"

namespace cellsrv::sim {
namespace {

using ::testing::HasSubstr;

constexpr double kDegree = 3.14159265358979323846 / 180.0;

double RotationAngle(const Eigen::Isometry3d& a, const Eigen::Isometry3d& b) {
  return Eigen::AngleAxisd(a.linear().transpose() * b.linear()).angle();
}

TEST(MockCellConfigTest, DeployedFileHoldsTheStructDefaults) {
  const MockCellConfig file = LoadMockCellConfig(CELL_MOCK_CELL_TOML);
  const MockCellConfig defaults;
  // The paper's figures.
  EXPECT_EQ(file.scanner.settings.model.noise_sigma_mm, 0.03);
  EXPECT_EQ(file.robot.repeatability.rp_mm, 0.02);
  EXPECT_TRUE(file.T_world_base.isApprox(Eigen::Isometry3d::Identity(), 0.0));
  // Scene.
  EXPECT_EQ(file.scene.table.height_mm, defaults.scene.table.height_mm);
  EXPECT_EQ(file.scene.table.size_mm, defaults.scene.table.size_mm);
  EXPECT_EQ(file.scene.table.material.reflectance, defaults.scene.table.material.reflectance);
  EXPECT_EQ(file.scene.ball_center_mm, defaults.scene.ball_center_mm);
  EXPECT_EQ(file.scene.ball_diameter_mm, 25.4);
  EXPECT_TRUE(file.scene.part_mesh.empty());
  EXPECT_FALSE(file.scene.placement.random);
  EXPECT_TRUE(file.scene.placement.T_world_part.isApprox(defaults.scene.placement.T_world_part));
  EXPECT_NEAR(file.scene.placement.random_settings.max_tilt_rad,
              defaults.scene.placement.random_settings.max_tilt_rad, 1e-15);
  EXPECT_FALSE(file.scene.placement.seed.has_value());
  EXPECT_EQ(file.scene.procedural.length_mm, defaults.scene.procedural.length_mm);
  EXPECT_EQ(file.scene.procedural.fillet_radius_mm, 4.0);
  EXPECT_NEAR(file.scene.procedural.bend_angle_rad, defaults.scene.procedural.bend_angle_rad,
              1e-15);
  // Scanner.
  const LaserScannerSettings& m = file.scanner.settings.model;
  const LaserScannerSettings& dm = defaults.scanner.settings.model;
  EXPECT_EQ(m.points_per_profile, 1280);
  EXPECT_EQ(m.z_min_mm, dm.z_min_mm);
  EXPECT_EQ(m.z_max_mm, dm.z_max_mm);
  EXPECT_EQ(m.spike_fraction, dm.spike_fraction);
  EXPECT_NEAR(m.grazing_limit_rad, dm.grazing_limit_rad, 1e-15);
  EXPECT_EQ(file.scanner.settings.exposure, defaults.scanner.settings.exposure);
  EXPECT_EQ(file.scanner.settings.buffer_capacity, defaults.scanner.settings.buffer_capacity);
  EXPECT_EQ(file.scanner.nominal_T_wrist_laser.position_mm,
            defaults.scanner.nominal_T_wrist_laser.position_mm);
  EXPECT_NEAR(file.scanner.mounting_error.rotation_error_rad, 1.0 * kDegree, 1e-15);
  EXPECT_EQ(file.scanner.mounting_error.translation_error_mm, 3.0);
  EXPECT_FALSE(file.scanner.seed.has_value());
  // Tool and cameras.
  EXPECT_EQ(file.tool.shaft_radius_mm, defaults.tool.shaft_radius_mm);
  EXPECT_EQ(file.tool.cone_length_mm, defaults.tool.cone_length_mm);
  ASSERT_EQ(file.cameras.size(), 3u);
  for (std::size_t i = 0; i < 3; ++i) {
    const MockCameraConfig& c = file.cameras[i];
    const MockCameraConfig& d = defaults.cameras[i];
    SCOPED_TRACE(c.id);
    EXPECT_EQ(c.id, d.id);
    EXPECT_EQ(c.eye_mm, d.eye_mm);
    EXPECT_EQ(c.look_at_mm, d.look_at_mm);
    EXPECT_EQ(c.up, d.up);
    EXPECT_EQ(c.settings.intrinsics.fx, d.settings.intrinsics.fx);
    EXPECT_EQ(c.settings.intrinsics.k1, d.settings.intrinsics.k1);
    EXPECT_EQ(c.settings.initial_ptz, d.settings.initial_ptz);
    EXPECT_EQ(c.settings.has_ptz, d.settings.has_ptz);
    EXPECT_EQ(c.settings.exposure, d.settings.exposure);
    EXPECT_EQ(c.settings.silhouette.effects.blur_sigma_px,
              d.settings.silhouette.effects.blur_sigma_px);
    EXPECT_EQ(c.settings.scene_render.effects.blur_sigma_px,
              d.settings.scene_render.effects.blur_sigma_px);
    EXPECT_EQ(c.settings.scene_render.light_direction, d.settings.scene_render.light_direction);
  }
  EXPECT_EQ(file.cameras[2].id, "overhead");
  EXPECT_FALSE(file.cameras[2].settings.has_ptz);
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

TEST(MockCellConfigTest, TyposAndInvalidValuesAreRejectedNamingTheKey) {
  EXPECT_THAT(ErrorOf("[scanner]\nnoise_sigma = 0.1\n"),
              HasSubstr("test.toml: scanner.noise_sigma: unknown key"));
  EXPECT_THAT(ErrorOf("[scanner.mounting]\nrotation_error = 1\n"),
              HasSubstr("scanner.mounting.rotation_error: unknown key"));
  EXPECT_THAT(ErrorOf("[cameras.tool_a]\nfxx = 1000\n"),
              HasSubstr("cameras.tool_a.fxx: unknown key"));
  EXPECT_THAT(ErrorOf("[cameras.tool_c]\nfx = 1000\n"), HasSubstr("cameras.tool_c: unknown key"));
  // Silhouette keys do not belong to the overhead (scene) view.
  EXPECT_THAT(ErrorOf("[cameras.overhead]\nvignetting = 0.1\n"),
              HasSubstr("cameras.overhead.vignetting: unknown key"));
  EXPECT_THAT(ErrorOf("[sceen.table]\nheight_mm = 1\n"), HasSubstr("sceen: unknown key"));
  EXPECT_THAT(ErrorOf("[scene.part.procedural]\nfillet_mm = 3\n"),
              HasSubstr("scene.part.procedural.fillet_mm: unknown key"));
  EXPECT_THAT(ErrorOf("[robot.physical_tool]\nshaft_radius = 3\n"),
              HasSubstr("robot.physical_tool.shaft_radius: unknown key"));
  EXPECT_THAT(ErrorOf("[scene.part]\nplacement = \"randm\"\n"),
              HasSubstr("scene.part.placement: must be \"fixed\" or \"random\""));
  EXPECT_THAT(ErrorOf("[scene.part]\nrandom_max_tilt_deg = 6\n"),
              HasSubstr("scene.part.random_max_tilt_deg"));
  EXPECT_THAT(ErrorOf("[scanner]\npoints_per_profile = 5000\n"),
              HasSubstr("scanner.points_per_profile: must be an integer in [2, 4096]"));
  EXPECT_THAT(ErrorOf("[scanner]\nz_min_mm = 140\n"), HasSubstr("scanner: "));
  EXPECT_THAT(ErrorOf("[cameras.overhead]\nshadows = 1\n"),
              HasSubstr("cameras.overhead.shadows: must be true or false"));
  EXPECT_THAT(ErrorOf("[cameras.tool_b]\nzoom = 20\n"), HasSubstr("cameras.tool_b"));
}

TEST(MockCellConfigTest, AMissingMeshFileIsAConfigurationErrorNamingTheFile) {
  MockCellConfig config;
  config.scene.part_mesh = "/nonexistent/part.stl";
  try {
    MockCell cell(config);
    FAIL();
  } catch (const DriverError& e) {
    EXPECT_EQ(e.reason(), DriverErrorReason::kConfiguration);
    EXPECT_THAT(e.what(), HasSubstr("/nonexistent/part.stl"));
  }
}

TEST(MockCellConfigTest, TheCellExposesItsDevicesAndTheirGroundTruth) {
  const MockCellConfig config = LoadMockCellConfig(CELL_MOCK_CELL_TOML);
  MockCell cell(config);
  EXPECT_EQ(cell.scanner().id(), "scanner");
  EXPECT_EQ(cell.scanner().info().points_per_profile, 1280);
  ASSERT_EQ(cell.cameras().size(), 3u);
  EXPECT_EQ(&cell.camera("tool_b"), cell.cameras()[1]);
  EXPECT_THROW(cell.camera("nope"), DriverError);

  const MockCell::GroundTruth truth = cell.Truth();
  // The true mounting is off the drawing by exactly the configured misalignment.
  const Eigen::Isometry3d nominal = config.scanner.nominal_T_wrist_laser.ToIsometry();
  EXPECT_NEAR(RotationAngle(nominal, truth.T_wrist_laser()), 1.0 * kDegree, 1e-12);
  EXPECT_NEAR((nominal.inverse() * truth.T_wrist_laser()).translation().norm(), 3.0, 1e-12);
  // So is the tool: the drawing's straight needle, bent and offset by the seeded error.
  const Eigen::Isometry3d tool_drawing = config.nominal_T_wrist_tool.ToIsometry();
  EXPECT_NEAR(RotationAngle(tool_drawing, truth.T_wrist_tool()), 0.5 * kDegree, 1e-12);
  EXPECT_NEAR((tool_drawing.inverse() * truth.T_wrist_tool()).translation().norm(), 1.5, 1e-12);
  EXPECT_TRUE(truth.T_wrist_tool().isApprox(
      cell.robot().Truth().physical_T_wrist_tool().ToIsometry(), 1e-15));
  // The feature truth: one curve, in the part and (moved by the part pose) in the world.
  ASSERT_EQ(truth.feature_curves_part().size(), 1u);
  const auto& part = truth.feature_curves_part()[0];
  const auto world = truth.feature_curves_world();
  double length = 0.0;
  for (std::size_t i = 1; i < part.size(); ++i) length += (part[i] - part[i - 1]).norm();
  EXPECT_GT(length, 300.0);  // 300 mm in plan plus the rise
  EXPECT_LT(length, 310.0);
  EXPECT_LT((world[0][10] - truth.T_world_part() * part[10]).norm(), 1e-12);
  EXPECT_LT((truth.T_world_part().translation() - Eigen::Vector3d(450, 0, 0)).norm(), 1e-12);
  EXPECT_EQ(truth.ball_center_world_mm(), config.scene.ball_center_mm);
  // The laser and the tool are where the arm's physical flange puts them.
  const Eigen::Isometry3d flange = cell.robot().Truth().T_base_wrist().ToIsometry();
  EXPECT_TRUE(truth.T_world_laser_now().isApprox(flange * truth.T_wrist_laser(), 1e-12));
  EXPECT_TRUE(truth.T_world_tool_now().isApprox(flange * truth.T_wrist_tool(), 1e-12));
  // Cameras: the two tool cameras are about 90 degrees apart.
  const Eigen::Vector3d a = truth.T_world_camera("tool_a").linear().col(2);
  const Eigen::Vector3d b = truth.T_world_camera("tool_b").linear().col(2);
  EXPECT_NEAR(std::acos(a.dot(b)), 90.0 * kDegree, 5.0 * kDegree);
  EXPECT_EQ(truth.camera_intrinsics("tool_a").fx, 2.0 * 1760.0);  // zoom 2
}

TEST(MockCellConfigTest, TheTrueToolIsTheDrawingWithASeededMountingError) {
  MockCellConfig config;
  config.seed = 5;
  config.nominal_T_wrist_tool.position_mm = Eigen::Vector3d(0.0, 0.0, 120.0);
  const auto true_tool = [](const MockCellConfig& c) { return MockCell(c).Truth().T_wrist_tool(); };
  const Eigen::Isometry3d drawing = config.nominal_T_wrist_tool.ToIsometry();
  const Eigen::Isometry3d a = true_tool(config);
  // The error has exactly the configured size, in the tool frame.
  EXPECT_NEAR(RotationAngle(drawing, a), config.tool_mounting_error.rotation_error_rad, 1e-12);
  EXPECT_NEAR((drawing.inverse() * a).translation().norm(),
              config.tool_mounting_error.translation_error_mm, 1e-12);
  // Same seed, same tool; the arm, the cameras and the simulation API all see it.
  EXPECT_TRUE(true_tool(config).isApprox(a, 0.0));
  {
    MockCell cell(config);
    EXPECT_TRUE(cell.robot().Truth().physical_T_wrist_tool().ToIsometry().isApprox(a, 1e-15));
    const Eigen::Isometry3d flange = cell.robot().Truth().T_base_wrist().ToIsometry();
    EXPECT_TRUE(cell.Truth().T_world_tool_now().isApprox(flange * a, 1e-12));
  }
  // The stream derives from the cell seed, and an explicit seed overrides it.
  MockCellConfig other = config;
  other.seed = 6;
  EXPECT_GT((true_tool(other).translation() - a.translation()).norm(), 1e-3);
  other.tool_mounting_seed = Rng::DeriveSeed(5, "robot.tool.mounting");
  EXPECT_TRUE(true_tool(other).isApprox(a, 0.0));
  // No error: the true tool is the drawing exactly.
  MockCellConfig exact = config;
  exact.tool_mounting_error = MountingError{0.0, 0.0};
  EXPECT_TRUE(true_tool(exact).isApprox(drawing, 0.0));
  // A non-finite error is a configuration error naming the tool mounting.
  exact.tool_mounting_error.translation_error_mm = NAN;
  try {
    MockCell cell(exact);
    ADD_FAILURE() << "accepted a NaN tool mounting error";
  } catch (const DriverError& e) {
    EXPECT_EQ(e.reason(), DriverErrorReason::kConfiguration);
    EXPECT_THAT(e.what(), HasSubstr("tool mounting"));
  }
}

TEST(MockCellConfigTest, PlacingAPartMovesTheSceneAndTheFeatureTruth) {
  MockCell cell(LoadMockCellConfig(CELL_MOCK_CELL_TOML));
  const Eigen::Isometry3d T = cell.PlacePartRandomly(7);
  EXPECT_TRUE(cell.Truth().T_world_part().isApprox(T));
  EXPECT_TRUE(cell.scene().part_pose(cell.Truth().part_object_id()).isApprox(T));
  const Eigen::Vector3d z = T.linear().col(2);
  EXPECT_LT(std::acos(z.z()), 5.0 * std::sqrt(2.0) * kDegree);
  EXPECT_NE(T.translation(), Eigen::Vector3d(450, 0, 0));
  const auto world = cell.Truth().feature_curves_world();
  EXPECT_LT((world[0][0] - T * cell.Truth().feature_curves_part()[0][0]).norm(), 1e-9);
  // A ray straight down through the new feature point hits the part there.
  const Eigen::Vector3d p = world[0][world[0].size() / 2];
  Ray ray;
  ray.origin = p + Eigen::Vector3d(0, 0, 100);
  ray.direction = -Eigen::Vector3d::UnitZ();
  const RayHit hit = cell.scene().CastRay(ray);
  ASSERT_TRUE(hit.hit());
  EXPECT_EQ(hit.object, cell.Truth().part_object_id());
  EXPECT_LT((hit.point - p).norm(), 0.5);
  // A random placement from the file's table uses the same rule: same seed, same pose.
  EXPECT_TRUE(cell.PlacePartRandomly(7).isApprox(T, 0.0));
  EXPECT_THROW(cell.PlacePart(Eigen::Isometry3d(Eigen::Translation3d(NAN, 0, 0))), DriverError);
}

TEST(MockCellConfigTest, ScannerFaultsCanBeInjected) {
  MockCell cell(LoadMockCellConfig(CELL_MOCK_CELL_TOML));
  SimProfileScanner& scanner = cell.scanner();
  scanner.Configure();
  scanner.Activate();
  // A dropout burst empties every profile exposed during it, wherever the laser looks.
  cell.InjectScannerDropoutBurst(std::chrono::milliseconds(100));
  EXPECT_EQ(scanner.Snapshot().num_valid(), 0u);
  cell.clock().SleepFor(std::chrono::milliseconds(200));
  cell.SetScannerNoiseSigma(0.5);
  cell.SetScannerNoiseSigma(-1.0);
  EXPECT_THROW(cell.SetScannerNoiseSigma(NAN), DriverError);
  cell.SetScannerDisconnected(true);
  EXPECT_EQ(scanner.state(), Lifecycle::kFault);
  EXPECT_THROW(scanner.Reset(), DriverError);
  cell.SetScannerDisconnected(false);
  scanner.Reset();
  EXPECT_EQ(scanner.state(), Lifecycle::kInactive);
}

TEST(MockCellConfigTest, TheToolCamerasSeeThePhysicalToolWhereItTrulyIs) {
  MockCell cell(LoadMockCellConfig(CELL_MOCK_CELL_TOML));
  SimRobot& robot = cell.robot();
  robot.Configure();
  robot.Activate();
  // The controller believes the tool is the physical one: its TCP goes to the calibration area.
  robot.SetTool(Pose::FromIsometry(cell.Truth().T_wrist_tool()));
  Pose target;
  target.position_mm = Eigen::Vector3d(400.0, -250.0, 200.0);
  target.orientation = Eigen::AngleAxisd(3.14159265358979323846, Eigen::Vector3d::UnitY());
  robot.MoveJointsToPose(target, JointMotion{});
  ASSERT_TRUE(robot.WaitMotionDone(std::chrono::seconds(30)));
  cell.clock().SleepFor(std::chrono::milliseconds(500));  // settle
  const Eigen::Isometry3d T_world_tool = cell.Truth().T_world_tool_now();
  for (const char* id : {"tool_a", "tool_b"}) {
    SCOPED_TRACE(id);
    SimCamera& camera = cell.camera(id);
    camera.Configure();
    camera.Activate();
    const cv::Mat image = camera.Grab().image;
    ASSERT_EQ(image.type(), CV_8UC1);
    const Eigen::Isometry3d T_camera_world = cell.Truth().T_world_camera(id).inverse();
    const PinholeCamera k = cell.Truth().camera_intrinsics(id);
    // A point on the shaft 30 mm above the tip is dark; 15 mm beside the tip is backlit.
    const auto shaft = k.Project(T_camera_world * T_world_tool * Eigen::Vector3d(0, 0, -30));
    const auto beside =
        k.Project(T_camera_world * (T_world_tool.translation() + Eigen::Vector3d(0, 0, -15)));
    ASSERT_TRUE(shaft && beside);
    ASSERT_GE(shaft->x(), 0);
    ASSERT_LT(shaft->x(), image.cols);
    ASSERT_GE(shaft->y(), 0);
    ASSERT_LT(shaft->y(), image.rows);
    EXPECT_LT(image.at<std::uint8_t>(static_cast<int>(std::lround(shaft->y())),
                                     static_cast<int>(std::lround(shaft->x()))),
              80);
    EXPECT_GT(image.at<std::uint8_t>(static_cast<int>(std::lround(beside->y())),
                                     static_cast<int>(std::lround(beside->x()))),
              150);
  }
}

TEST(MockCellConfigTest, TheOverheadCameraShowsThePartWhereTheSceneHasIt) {
  MockCell cell(LoadMockCellConfig(CELL_MOCK_CELL_TOML));
  SimCamera& camera = cell.camera("overhead");
  camera.Configure();
  camera.Activate();
  const cv::Mat image = camera.Grab().image;
  const Eigen::Isometry3d T_world_camera = cell.Truth().T_world_camera("overhead");
  const PinholeCamera k = cell.Truth().camera_intrinsics("overhead");
  // Classify a grid of pixels by what the true camera ray hits, and compare their grey levels:
  // the part (reflectance 0.6) must be brighter than the table (0.35) where the scene has it.
  double part_sum = 0.0, table_sum = 0.0;
  int part_n = 0, table_n = 0;
  for (int v = 8; v < image.rows; v += 16) {
    for (int u = 8; u < image.cols; u += 16) {
      Ray ray;
      ray.origin = T_world_camera.translation();
      ray.direction = T_world_camera.linear() * k.Unproject(Eigen::Vector2d(u, v));
      const RayHit hit = cell.scene().CastRay(ray);
      if (!hit.hit() || hit.normal.z() < 0.99) continue;  // horizontal surfaces only
      const double grey = image.at<std::uint8_t>(v, u);
      if (hit.object == cell.Truth().part_object_id()) {
        part_sum += grey;
        ++part_n;
      } else if (hit.object == Scene::kTable) {
        table_sum += grey;
        ++table_n;
      }
    }
  }
  ASSERT_GT(part_n, 50);
  ASSERT_GT(table_n, 500);
  EXPECT_GT(part_sum / part_n, table_sum / table_n + 20.0);
}

TEST(MockCellConfigTest, PlacingAPartWhileTheClockRunsInRealTimeKeepsTheDevicesWorking) {
  MockCell cell(LoadMockCellConfig(CELL_MOCK_CELL_TOML));
  SimProfileScanner& scanner = cell.scanner();
  SimCamera& overhead = cell.camera("overhead");
  scanner.Configure();
  scanner.Activate();
  overhead.Configure();
  overhead.Activate();
  cell.clock().StartRealTime(std::numeric_limits<double>::infinity());
  scanner.StartFreeRunning(2000.0);
  // The stepping thread measures profiles while this thread rebuilds the scene and renders.
  for (std::uint64_t seed = 1; seed <= 5; ++seed) cell.PlacePartRandomly(seed);
  const CameraFrame frame = overhead.Grab();
  EXPECT_EQ(frame.image.rows, 1024);
  EXPECT_TRUE(scanner.WaitForProfiles(100, cell.clock().now() + std::chrono::seconds(10)));
  scanner.StopFreeRunning();
  cell.clock().StopRealTime();
  EXPECT_GE(scanner.ReadProfiles(100000).size(), 100u);
}

}  // namespace
}  // namespace cellsrv::sim
