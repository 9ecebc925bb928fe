// The mock cell's configuration (deploy/mock-cell.toml: scene, scanner, cameras, tool) and the
// MockCell built from it: defaults, rejected typos, the ground truth (including the seeded tool
// mounting), part placement, scanner faults, and the tool cameras seeing the physical tool where
// it truly is.

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <limits>
#include <string>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "cellsrv/drivers/sim/rng.h"
#include "cellsrv/drivers/sim/scene/mesh.h"
#include "cellsrv/drivers/sim/scene/procedural_part.h"
#include "cellsrv/drivers/units.h"
#include "mock_cell_test_util.h"

namespace cellsrv::sim {
namespace {

using ::testing::HasSubstr;

double RotationAngle(const Eigen::Isometry3d& a, const Eigen::Isometry3d& b) {
  return Eigen::AngleAxisd(a.linear().transpose() * b.linear()).angle();
}

// The true tool is the drawing bent at its root and offset, exactly by the configured sizes: a
// rotation of `error.rotation_error_rad` about an axis across the tool through the root (the
// foot of the flange origin on the tool axis) and an offset of `error.translation_error_mm`, so
// that the tip moves by the bend's 2 L sin(angle / 2) plus the offset. Returns the tip's
// displacement from the drawing [mm].
double ExpectBentAtTheRootAndOffset(const Eigen::Isometry3d& drawing,
                                    const Eigen::Isometry3d& true_tool, const MountingError& error,
                                    std::uint64_t seed) {
  const Eigen::Isometry3d T_error = drawing.inverse() * true_tool;  // in the tool frame
  const Eigen::AngleAxisd rotation(T_error.linear());
  EXPECT_NEAR(rotation.angle(), error.rotation_error_rad, 1e-12);
  EXPECT_NEAR(rotation.axis().z(), 0.0, 1e-9) << "a bend turns the tool about an axis across it";
  const Eigen::Vector3d root(0.0, 0.0, (drawing.inverse() * Eigen::Vector3d::Zero()).z());
  const Eigen::Vector3d bend = root - T_error.linear() * root;  // how the bend alone moves the tip
  EXPECT_NEAR(bend.norm(), 2.0 * root.norm() * std::sin(0.5 * error.rotation_error_rad), 1e-12);
  const Eigen::Vector3d offset = T_error.translation() - bend;
  EXPECT_NEAR(offset.norm(), error.translation_error_mm, 1e-12);
  // The two parts are the seeded bend and the seeded offset each alone, added.
  const Eigen::Isometry3d bend_only =
      drawing.inverse() * TrueToolMounting(drawing, {error.rotation_error_rad, 0.0}, seed);
  const Eigen::Isometry3d offset_only =
      drawing.inverse() * TrueToolMounting(drawing, {0.0, error.translation_error_mm}, seed);
  EXPECT_LT((bend_only.translation() - bend).norm(), 1e-12);
  EXPECT_LT((offset_only.translation() - offset).norm(), 1e-12);
  EXPECT_TRUE(bend_only.linear().isApprox(T_error.linear(), 1e-15));
  // The root itself moves by the offset only: the tool bends there.
  EXPECT_LT((T_error * root - root - offset).norm(), 1e-12);
  return T_error.translation().norm();
}

// Field by field: `file` holds `defaults` wherever the deployed file sets a key, exactly (the
// reader converts degrees with kRadPerDeg and the defaults are written with DegToRad).
#define EXPECT_SAME(field) EXPECT_EQ(file.field, defaults.field) << #field
#define EXPECT_SAME_POSE(field)                                                                \
  do {                                                                                         \
    EXPECT_EQ(file.field.position_mm, defaults.field.position_mm) << #field;                   \
    EXPECT_EQ(file.field.orientation.coeffs(), defaults.field.orientation.coeffs()) << #field; \
  } while (false)
#define EXPECT_SAME_ISOMETRY(field) \
  EXPECT_EQ(file.field.matrix(), defaults.field.matrix()) << #field

void ExpectRobotDefaults(const MockCellConfig& file, const MockCellConfig& defaults) {
  EXPECT_SAME(robot.id);
  EXPECT_SAME(robot.seed);
  EXPECT_SAME(robot.initial_joints);
  EXPECT_SAME_ISOMETRY(T_world_base);
  // [robot.physical_tool] and its mounting.
  EXPECT_SAME(tool.shaft_radius_mm);
  EXPECT_SAME(tool.shaft_length_mm);
  EXPECT_SAME(tool.cone_length_mm);
  EXPECT_SAME(tool.reflectance);
  EXPECT_SAME_POSE(nominal_T_wrist_tool);
  EXPECT_SAME(tool_mounting_error.rotation_error_rad);
  EXPECT_SAME(tool_mounting_error.translation_error_mm);
  EXPECT_SAME(tool_mounting_seed);
  // [robot.kinematic_errors]
  EXPECT_SAME(robot.kinematic_errors.link_length_sigma_mm);
  EXPECT_SAME(robot.kinematic_errors.twist_sigma_rad);
  EXPECT_SAME(robot.kinematic_errors.joint_zero_sigma_rad);
  // The file gives micro-radians per N m; 2.5 * 1e-6 and 2.5e-6 may differ in the last bit.
  for (int j = 0; j < kNumJoints; ++j) {
    EXPECT_DOUBLE_EQ(file.robot.kinematic_errors.compliance_rad_per_nm[j],
                     defaults.robot.kinematic_errors.compliance_rad_per_nm[j])
        << "compliance of joint " << j + 1;
  }
  EXPECT_SAME(robot.kinematic_errors.upper_arm_mass_kg);
  EXPECT_SAME(robot.kinematic_errors.forearm_mass_kg);
  EXPECT_SAME(robot.kinematic_errors.payload_mass_kg);
  // [robot.repeatability], [robot.servo], [robot.latch_link], [robot.jog], [robot.motion]
  EXPECT_SAME(robot.repeatability.rp_mm);
  EXPECT_SAME(robot.repeatability.settle_time_constant_s);
  EXPECT_SAME(robot.servo.lag_s);
  EXPECT_SAME(robot.servo.vibration_frequency_hz);
  EXPECT_SAME(robot.servo.vibration_damping_ratio);
  EXPECT_SAME(robot.servo.vibration_gain);
  EXPECT_SAME(robot.latch_link.min_latency_s);
  EXPECT_SAME(robot.latch_link.max_latency_s);
  EXPECT_SAME(robot.latch_link.spike_probability);
  EXPECT_SAME(robot.latch_link.spike_latency_s);
  EXPECT_SAME(robot.jog.max_tcp_speed_mm_per_s);
  EXPECT_SAME(robot.jog.max_angular_speed_rad_per_s);
  EXPECT_SAME(robot.jog.joint_speed_fraction);
  EXPECT_SAME(robot.jog.accel_mm_per_s2);
  EXPECT_SAME(robot.jog.angular_accel_rad_per_s2);
  EXPECT_SAME(robot.jog.joint_accel_fraction);
  EXPECT_SAME(robot.stop_and_look_s);
  EXPECT_SAME(robot.stop_decel_mm_per_s2);
  EXPECT_SAME(robot.stop_decel_rad_per_s2);
  EXPECT_SAME(robot.max_tcp_speed_mm_per_s);
}

void ExpectSceneDefaults(const MockCellConfig& file, const MockCellConfig& defaults) {
  EXPECT_SAME(scene.table.height_mm);
  EXPECT_SAME(scene.table.center_xy_mm);
  EXPECT_SAME(scene.table.size_mm);
  EXPECT_SAME(scene.table.material.reflectance);
  EXPECT_SAME(scene.ball_center_mm);
  EXPECT_SAME(scene.ball_diameter_mm);
  EXPECT_SAME(scene.ball_reflectance);
  EXPECT_EQ(file.scene.part_mesh.string(), defaults.scene.part_mesh.string());
  EXPECT_SAME(scene.sharp_edge_threshold_rad);
  EXPECT_SAME(scene.part_reflectance);
  EXPECT_SAME(scene.placement.random);
  EXPECT_SAME_ISOMETRY(scene.placement.T_world_part);
  EXPECT_SAME(scene.placement.random_settings.center_xy_mm);
  EXPECT_SAME(scene.placement.random_settings.half_extent_mm);
  EXPECT_SAME(scene.placement.random_settings.max_tilt_rad);
  EXPECT_SAME(scene.placement.seed);
  EXPECT_SAME(scene.procedural.length_mm);
  EXPECT_SAME(scene.procedural.height_mm);
  EXPECT_SAME(scene.procedural.height_rise_mm);
  EXPECT_SAME(scene.procedural.width_mm);
  EXPECT_SAME(scene.procedural.fillet_radius_mm);
  EXPECT_SAME(scene.procedural.bend_angle_rad);
  EXPECT_SAME(scene.procedural.bend_width_mm);
  EXPECT_SAME(scene.procedural.station_spacing_mm);
  EXPECT_SAME(scene.procedural.fillet_segments);
  EXPECT_SAME(scene.procedural.face_subdivisions);
  EXPECT_SAME(scene.procedural.feature_spacing_mm);
}

void ExpectScannerDefaults(const MockCellConfig& file, const MockCellConfig& defaults) {
  EXPECT_SAME(scanner.id);
  EXPECT_SAME(scanner.settings.model.points_per_profile);
  EXPECT_SAME(scanner.settings.model.z_min_mm);
  EXPECT_SAME(scanner.settings.model.z_max_mm);
  EXPECT_SAME(scanner.settings.model.field_width_mm);
  EXPECT_SAME(scanner.settings.model.camera_position_mm);
  EXPECT_SAME(scanner.settings.model.noise_sigma_mm);
  EXPECT_SAME(scanner.settings.model.spike_fraction);
  EXPECT_SAME(scanner.settings.model.spike_min_mm);
  EXPECT_SAME(scanner.settings.model.spike_max_mm);
  EXPECT_SAME(scanner.settings.model.grazing_limit_rad);
  EXPECT_SAME(scanner.settings.model.grazing_band_rad);
  EXPECT_SAME(scanner.settings.model.min_signal);
  EXPECT_SAME(scanner.settings.max_rate_hz);
  EXPECT_SAME(scanner.settings.exposure);
  EXPECT_SAME(scanner.settings.buffer_capacity);
  EXPECT_SAME(scanner.seed);
  EXPECT_SAME_POSE(scanner.nominal_T_wrist_laser);
  EXPECT_SAME(scanner.mounting_error.rotation_error_rad);
  EXPECT_SAME(scanner.mounting_error.translation_error_mm);
  EXPECT_SAME(scanner.mounting_seed);
}

void ExpectCameraDefaults(const MockCameraConfig& file, const MockCameraConfig& defaults) {
  SCOPED_TRACE(file.id);
  EXPECT_SAME(id);
  EXPECT_SAME(eye_mm);
  EXPECT_SAME(look_at_mm);
  EXPECT_SAME(up);
  EXPECT_SAME(seed);
  EXPECT_SAME(settings.view);
  EXPECT_SAME(settings.intrinsics.width);
  EXPECT_SAME(settings.intrinsics.height);
  EXPECT_SAME(settings.intrinsics.fx);
  EXPECT_SAME(settings.intrinsics.fy);
  EXPECT_SAME(settings.intrinsics.cx);
  EXPECT_SAME(settings.intrinsics.cy);
  EXPECT_SAME(settings.intrinsics.k1);
  EXPECT_SAME(settings.intrinsics.k2);
  EXPECT_SAME(settings.intrinsics.k3);
  EXPECT_SAME(settings.has_ptz);
  EXPECT_SAME(settings.initial_ptz);
  EXPECT_SAME(settings.ptz_limits.pan_min_rad);
  EXPECT_SAME(settings.ptz_limits.pan_max_rad);
  EXPECT_SAME(settings.ptz_limits.tilt_min_rad);
  EXPECT_SAME(settings.ptz_limits.tilt_max_rad);
  EXPECT_SAME(settings.ptz_limits.zoom_max);
  EXPECT_SAME(settings.exposure);
  EXPECT_SAME(settings.silhouette.background);
  EXPECT_SAME(settings.silhouette.vignetting);
  EXPECT_SAME(settings.silhouette.tool);
  EXPECT_SAME(settings.silhouette.supersampling);
  EXPECT_SAME(settings.silhouette.effects.blur_sigma_px);
  EXPECT_SAME(settings.silhouette.effects.noise_sigma);
  EXPECT_SAME(settings.scene_render.light_direction);
  EXPECT_SAME(settings.scene_render.light);
  EXPECT_SAME(settings.scene_render.ambient);
  EXPECT_SAME(settings.scene_render.background);
  EXPECT_SAME(settings.scene_render.shadows);
  EXPECT_SAME(settings.scene_render.effects.blur_sigma_px);
  EXPECT_SAME(settings.scene_render.effects.noise_sigma);
}

// deploy/mock-cell.toml promises that a missing key takes the default it shows: so every key it
// sets must hold the built-in default (MockCellConfig{}), and any drift between the two fails
// here.
TEST(MockCellConfigTest, DeployedFileShowsTheBuiltInDefaultsOnEveryField) {
  const MockCellConfig file = LoadMockCellConfig(CELL_MOCK_CELL_TOML);
  const MockCellConfig defaults;
  EXPECT_SAME(seed);
  EXPECT_SAME(real_time_factor);
  ExpectRobotDefaults(file, defaults);
  ExpectSceneDefaults(file, defaults);
  ExpectScannerDefaults(file, defaults);
  ASSERT_EQ(file.cameras.size(), defaults.cameras.size());
  for (std::size_t i = 0; i < file.cameras.size(); ++i) {
    ExpectCameraDefaults(file.cameras[i], defaults.cameras[i]);
  }
  // The figures the file documents in its comments.
  EXPECT_EQ(file.scanner.settings.model.noise_sigma_mm, 0.03);
  EXPECT_EQ(file.robot.repeatability.rp_mm, 0.02);
  EXPECT_EQ(file.scanner.mounting_error.rotation_error_rad, DegToRad(1.0));
  EXPECT_EQ(file.scanner.mounting_error.translation_error_mm, 3.0);
  EXPECT_EQ(file.tool_mounting_error.rotation_error_rad, DegToRad(0.5));
  EXPECT_EQ(file.tool_mounting_error.translation_error_mm, 1.5);
}

#undef EXPECT_SAME
#undef EXPECT_SAME_POSE
#undef EXPECT_SAME_ISOMETRY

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
  EXPECT_NEAR(RotationAngle(nominal, truth.T_wrist_laser()), 1.0 * kRadPerDeg, 1e-12);
  EXPECT_NEAR((nominal.inverse() * truth.T_wrist_laser()).translation().norm(), 3.0, 1e-12);
  // So is the tool: the drawing's straight 150 mm needle, bent at its root by exactly 0.5 deg
  // (which alone moves the tip by 1.309 mm) and offset by exactly 1.5 mm.
  const Eigen::Isometry3d tool_drawing = config.nominal_T_wrist_tool.ToIsometry();
  EXPECT_NEAR(RotationAngle(tool_drawing, truth.T_wrist_tool()), 0.5 * kRadPerDeg, 1e-12);
  const double tip_mm =
      ExpectBentAtTheRootAndOffset(tool_drawing, truth.T_wrist_tool(), config.tool_mounting_error,
                                   Rng::DeriveSeed(config.seed, "robot.tool.mounting"));
  std::printf("true tool tip %.4f mm off the drawing (bend %.4f mm + offset 1.5 mm)\n", tip_mm,
              2.0 * 150.0 * std::sin(0.25 * kRadPerDeg));
  EXPECT_GT(tip_mm, 0.0);
  EXPECT_LE(tip_mm, 1.5 + 1.309 + 1e-3);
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
  EXPECT_NEAR(std::acos(a.dot(b)), 90.0 * kRadPerDeg, 5.0 * kRadPerDeg);
  EXPECT_EQ(truth.camera_intrinsics("tool_a").fx, 2.0 * 1760.0);  // zoom 2
}

double MaxSpacing(const std::vector<Eigen::Vector3d>& polyline) {
  double spacing = 0.0;
  for (std::size_t i = 1; i < polyline.size(); ++i) {
    spacing = std::max(spacing, (polyline[i] - polyline[i - 1]).norm());
  }
  return spacing;
}

// Whether every point of `sparse` occurs in `dense`, bit for bit and in order.
bool KeepsEveryPoint(const std::vector<Eigen::Vector3d>& sparse,
                     const std::vector<Eigen::Vector3d>& dense) {
  std::size_t next = 0;
  for (const Eigen::Vector3d& p : dense) {
    if (next < sparse.size() && p == sparse[next]) ++next;
  }
  return next == sparse.size();
}

// SimService.GetFeatureCurve promises dense polylines: the feature truth has a point at least
// every kFeatureCurveSpacingMm (0.1 mm), for a loaded mesh's sharp edges (which come from the
// mesh as one segment per edge, tens of millimetres long here) as for the procedural part, and
// keeps the curves' own points, ends included.
TEST(MockCellConfigTest, FeatureCurvesHaveAPointAtLeastEveryTenthOfAMillimetre) {
  ASSERT_EQ(kFeatureCurveSpacingMm, 0.1);
  {
    const MockCellConfig config;
    const MockCell cell(config);
    const auto& curves = cell.Truth().feature_curves_part();
    ASSERT_EQ(curves.size(), 1u);
    const std::vector<Eigen::Vector3d> exact =
        MakeFilletedBlock(config.scene.procedural).feature_curve_part;
    EXPECT_LE(MaxSpacing(curves[0]), kFeatureCurveSpacingMm + 1e-9);
    EXPECT_EQ(curves[0].front(), exact.front());
    EXPECT_EQ(curves[0].back(), exact.back());
    EXPECT_TRUE(KeepsEveryPoint(exact, curves[0]));
    std::printf("procedural part: %zu points, largest spacing %.4f mm\n", curves[0].size(),
                MaxSpacing(curves[0]));
  }
  {
    FilletedBlockSettings coarse;
    coarse.station_spacing_mm = 20.0;
    const std::filesystem::path path =
        std::filesystem::path(::testing::TempDir()) / "cellsrv_dense_feature_part.stl";
    WriteStlBinary(MakeFilletedBlock(coarse).mesh, path);
    MockCellConfig config;
    config.scene.part_mesh = path;
    const MockCell cell(config);
    const std::vector<std::vector<Eigen::Vector3d>> edges =
        SharpEdgePolylines(LoadMesh(path), config.scene.sharp_edge_threshold_rad);
    const auto& curves = cell.Truth().feature_curves_part();
    ASSERT_EQ(curves.size(), edges.size());
    double longest_edge = 0.0;
    std::size_t points = 0;
    for (std::size_t k = 0; k < curves.size(); ++k) {
      SCOPED_TRACE(k);
      longest_edge = std::max(longest_edge, MaxSpacing(edges[k]));
      points += curves[k].size();
      EXPECT_LE(MaxSpacing(curves[k]), kFeatureCurveSpacingMm + 1e-9);
      EXPECT_EQ(curves[k].front(), edges[k].front());
      EXPECT_EQ(curves[k].back(), edges[k].back());
      EXPECT_TRUE(KeepsEveryPoint(edges[k], curves[k]));
    }
    EXPECT_GT(longest_edge, 19.0);  // the mesh's own polylines are sparse
    std::printf("mesh part: %zu sharp-edge polylines, longest edge %.2f mm, %zu points\n",
                curves.size(), longest_edge, points);
    std::filesystem::remove(path);
  }
}

TEST(MockCellConfigTest, TheTrueToolIsTheDrawingWithASeededMountingError) {
  MockCellConfig config;
  config.seed = 5;
  config.nominal_T_wrist_tool.position_mm = Eigen::Vector3d(0.0, 0.0, 120.0);
  const auto true_tool = [](const MockCellConfig& c) { return MockCell(c).Truth().T_wrist_tool(); };
  const Eigen::Isometry3d drawing = config.nominal_T_wrist_tool.ToIsometry();
  const Eigen::Isometry3d a = true_tool(config);
  // The error has exactly the configured size, in the tool frame: bent at the root (120 mm
  // from the tip here), then offset.
  EXPECT_NEAR(RotationAngle(drawing, a), config.tool_mounting_error.rotation_error_rad, 1e-12);
  ExpectBentAtTheRootAndOffset(drawing, a, config.tool_mounting_error,
                               Rng::DeriveSeed(config.seed, "robot.tool.mounting"));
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
  EXPECT_LT(std::acos(z.z()), 5.0 * std::sqrt(2.0) * kRadPerDeg);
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
  target.position_mm = Eigen::Vector3d(330.0, -250.0, 60.0);
  target.orientation = Eigen::AngleAxisd(kPi, Eigen::Vector3d::UnitY());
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
