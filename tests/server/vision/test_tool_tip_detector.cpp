// The tool tip detector on images the mock cell's tool cameras render: the whole mock cell
// (MockCellConfig{}, the deployed cell) moves its arm so that the TRUE tool tip is in the tool
// cameras' shared view at several orientations, and the detected tip is compared with the true
// tip projected by the true camera model, distortion included; then repeated grabs measure the
// repeatability. Then what it must refuse: the tip below the view, the tool away, the tip at the
// image border. Direct renders (RenderToolSilhouette with the mock cell's camera settings, as
// MockCell builds its cameras) cover what the arm would reach only slowly: the tool pointing up,
// lying sideways, wholly in view, along the border, at a side border, and tools that are not
// the mock cell's (a blunt one, a needle-thin cone), no tool, noise.
//
// A limit of the truth, not of the detector: the renderer antialiases with 4 x 4 samples per
// pixel, which moves a straight edge by a few hundredths of a pixel depending on its sub-pixel
// phase, and the apex, where two flanks 37 deg apart meet, by 1 / sin(18.4 deg) = 3.2 times that:
// up to 0.16 px for a noise-free vertical tool at some phases. With 12 x 12 samples the same
// renders give the detector 0.01 px mean error (0.03 px at most).

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <opencv2/core.hpp>

#include "cellsrv/drivers/sim/mock_cell.h"
#include "cellsrv/drivers/sim/scene/camera_model.h"
#include "cellsrv/drivers/units.h"
#include "cellsrv/vision/tool_tip_detector.h"

namespace cellsrv::vision {
namespace {

using ::testing::HasSubstr;

constexpr std::array<const char*, 2> kToolCameras = {"tool_a", "tool_b"};
// The tool-tip calibration area both tool cameras look at (DefaultMockCameras).
const Eigen::Vector3d kCalibrationArea(330.0, -250.0, 60.0);

// The tool pointing down (its +z, out of the tip, along world -z), then tilted by `tilt_deg`
// about the world axis `axis`.
Eigen::Isometry3d ToolPose(const Eigen::Vector3d& tip, const Eigen::Vector3d& axis,
                           double tilt_deg) {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = (Eigen::AngleAxisd(DegToRad(tilt_deg), axis.normalized()) *
                Eigen::AngleAxisd(kPi, Eigen::Vector3d::UnitX()))
                   .toRotationMatrix();
  T.translation() = tip;
  return T;
}

// The true tip and the true image direction of the tool's axis (from the tip back along it),
// projected by the true camera model.
struct Truth {
  Eigen::Vector2d tip_px;
  Eigen::Vector2d axis;
};

Truth Project(const sim::PinholeCamera& camera, const Eigen::Isometry3d& T_world_camera,
              const Eigen::Isometry3d& T_world_tool) {
  const Eigen::Isometry3d T_camera_world = T_world_camera.inverse();
  const std::optional<Eigen::Vector2d> tip =
      camera.Project(T_camera_world * T_world_tool * Eigen::Vector3d::Zero());
  const std::optional<Eigen::Vector2d> back =
      camera.Project(T_camera_world * T_world_tool * Eigen::Vector3d(0.0, 0.0, -10.0));
  EXPECT_TRUE(tip && back);
  if (!tip || !back) return {};
  return {*tip, (*back - *tip).normalized()};
}

double AngleDeg(const Eigen::Vector2d& a, const Eigen::Vector2d& b) {
  return RadToDeg(std::acos(std::clamp(a.dot(b), -1.0, 1.0)));
}

// The whole mock cell with the arm and the two tool cameras active.
class ToolCameraCell {
 public:
  ToolCameraCell() : cell_(sim::MockCellConfig{}) {
    cell_.robot().Configure();
    cell_.robot().Activate();
    for (const char* id : kToolCameras) {
      cell_.camera(id).Configure();
      cell_.camera(id).Activate();
    }
    // The controller aims the drawing's tool; the physical one is bent and offset from it.
    cell_.robot().SetTool(cell_.config().nominal_T_wrist_tool);
  }

  // Moves the arm until the TRUE tool is at `target` (world): a joint move to it, then two
  // small linear moves that cancel the error measured by the truth (the arm's and the tool
  // mounting's errors barely change over a few mm, so it converges to microns). Waits for the
  // arm to settle each time, so the cameras see a still tool. Returns the true pose reached.
  Eigen::Isometry3d PlaceTool(const Eigen::Isometry3d& target) {
    sim::SimRobot& robot = cell_.robot();
    const Eigen::Isometry3d T_base_world = cell_.Truth().T_world_base().inverse();
    Eigen::Isometry3d command = target;
    robot.MoveJointsToPose(Pose::FromIsometry(T_base_world * command), JointMotion{});
    Settle();
    for (int i = 0; i < 2; ++i) {
      // truth = command * E, so command' = target * E^-1 puts the truth at the target.
      const Eigen::Isometry3d error = command.inverse() * cell_.Truth().T_world_tool_now();
      command = target * error.inverse();
      robot.MoveLinear(Pose::FromIsometry(T_base_world * command), CartesianMotion{});
      Settle();
    }
    return cell_.Truth().T_world_tool_now();
  }

  struct View {
    cv::Mat image;
    Truth truth;
  };
  View Grab(const char* id) {
    View view;
    view.image = cell_.camera(id).Grab().image;
    view.truth = Project(cell_.Truth().camera_intrinsics(id), cell_.Truth().T_world_camera(id),
                         cell_.Truth().T_world_tool_now());
    return view;
  }

  sim::MockCell& cell() { return cell_; }

 private:
  void Settle() {
    sim::SimRobot& robot = cell_.robot();
    EXPECT_TRUE(robot.WaitMotionDone(std::chrono::seconds(60)));
    EXPECT_EQ(robot.ReadState().motion_status, MotionStatus::kCompleted);
    // The structure rings after the encoders are in position (Robot::settle_time()).
    cell_.clock().SleepFor(robot.settle_time());
  }

  sim::MockCell cell_;
};

struct Timing {
  std::vector<double> ms;
  void Add(double t) { ms.push_back(t); }
  double Mean() const {
    double sum = 0.0;
    for (const double t : ms) sum += t;
    return ms.empty() ? 0.0 : sum / static_cast<double>(ms.size());
  }
  double Max() const { return ms.empty() ? 0.0 : *std::max_element(ms.begin(), ms.end()); }
};

ToolTipDetection TimedDetect(const cv::Mat& image, Timing& timing,
                             const ToolTipDetectorSettings& settings = {}) {
  const auto start = std::chrono::steady_clock::now();
  ToolTipDetection detection = DetectToolTip(image, settings);
  timing.Add(
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count());
  return detection;
}

struct Orientation {
  const char* name;
  Eigen::Vector3d tilt_axis;
  double tilt_deg;
  Eigen::Vector3d offset_mm;  // of the tip from the calibration area, so distortion matters
};

TEST(ToolTipDetectorTest, FindsTheTrueTipToSubPixelAtSeveralOrientationsInBothCameras) {
  ToolCameraCell rig;
  const std::vector<Orientation> orientations = {
      {"vertical", Eigen::Vector3d::UnitX(), 0.0, {0.0, 0.0, 0.0}},
      {"5 deg about x", Eigen::Vector3d::UnitX(), 5.0, {15.0, -15.0, 20.0}},
      {"15 deg about y", Eigen::Vector3d::UnitY(), 15.0, {-15.0, 15.0, -15.0}},
      {"30 deg about x+y", Eigen::Vector3d(1.0, 1.0, 0.0), 30.0, {10.0, 10.0, 10.0}},
      {"30 deg about x-y", Eigen::Vector3d(1.0, -1.0, 0.0), 30.0, {-10.0, -10.0, 0.0}},
      {"45 deg about x", Eigen::Vector3d::UnitX(), 45.0, {0.0, 0.0, 5.0}},
      {"45 deg about -y", -Eigen::Vector3d::UnitY(), 45.0, {0.0, 0.0, 5.0}},
  };
  Timing timing;
  double sum_error = 0.0, worst_error = 0.0, worst_axis_deg = 0.0;
  int count = 0;
  for (const Orientation& o : orientations) {
    const Eigen::Isometry3d target =
        ToolPose(kCalibrationArea + o.offset_mm, o.tilt_axis, o.tilt_deg);
    const Eigen::Isometry3d reached = rig.PlaceTool(target);
    EXPECT_LT((reached.translation() - target.translation()).norm(), 0.05) << o.name;
    for (const char* id : kToolCameras) {
      const ToolCameraCell::View view = rig.Grab(id);
      const ToolTipDetection d = TimedDetect(view.image, timing);
      ASSERT_TRUE(d.found) << o.name << ", " << id << ": " << d.message;
      const double error = (d.tip_px - view.truth.tip_px).norm();
      const double axis_deg = AngleDeg(d.axis_direction, view.truth.axis);
      std::printf(
          "%-17s %s: tip (%7.2f, %7.2f) px, error %.3f px (du %+.3f, dv %+.3f), std %.3f px, "
          "axis %.2f deg off, opening %.1f deg, flanks %d/%d and %d/%d points, rms %.3f and "
          "%.3f px\n",
          o.name, id, view.truth.tip_px.x(), view.truth.tip_px.y(), error,
          d.tip_px.x() - view.truth.tip_px.x(), d.tip_px.y() - view.truth.tip_px.y(), d.tip_std_px,
          axis_deg, RadToDeg(d.opening_angle_rad), d.flanks[0].num_inliers,
          d.flanks[0].num_edge_points, d.flanks[1].num_inliers, d.flanks[1].num_edge_points,
          d.flanks[0].residual_rms_px, d.flanks[1].residual_rms_px);
      // Sub-pixel on every image; the noise alone accounts for a few hundredths.
      EXPECT_LT(error, 0.3) << o.name << ", " << id;
      // The flanks' bisector is the axis up to perspective (the near flank looks steeper).
      EXPECT_LT(axis_deg, 2.0) << o.name << ", " << id;
      EXPECT_GT(d.score, 0.9) << o.name << ", " << id;
      sum_error += error;
      worst_error = std::max(worst_error, error);
      worst_axis_deg = std::max(worst_axis_deg, axis_deg);
      ++count;
    }
  }
  const double mean_error = sum_error / count;
  std::printf(
      "%d images: mean tip error %.3f px, worst %.3f px, worst axis %.2f deg; "
      "detection %.1f ms mean, %.1f ms max per %dx%d image\n",
      count, mean_error, worst_error, worst_axis_deg, timing.Mean(), timing.Max(),
      rig.cell().Truth().camera_intrinsics("tool_a").width,
      rig.cell().Truth().camera_intrinsics("tool_a").height);
  RecordProperty("mean_tip_error_px", std::to_string(mean_error));
  RecordProperty("worst_tip_error_px", std::to_string(worst_error));
  RecordProperty("mean_detection_ms", std::to_string(timing.Mean()));
  EXPECT_LT(mean_error, 0.15);
}

TEST(ToolTipDetectorTest, RepeatsOverGrabsWithFreshNoise) {
  ToolCameraCell rig;
  rig.PlaceTool(ToolPose(kCalibrationArea + Eigen::Vector3d(5.0, -5.0, 5.0),
                         Eigen::Vector3d(1.0, 1.0, 0.0), 15.0));
  constexpr int kGrabs = 8;
  Timing timing;
  for (const char* id : kToolCameras) {
    std::vector<Eigen::Vector2d> tips;
    Eigen::Vector2d true_tip = Eigen::Vector2d::Zero();
    double mean_std = 0.0;
    for (int i = 0; i < kGrabs; ++i) {
      const ToolCameraCell::View view = rig.Grab(id);
      const ToolTipDetection d = TimedDetect(view.image, timing);
      ASSERT_TRUE(d.found) << id << ": " << d.message;
      tips.push_back(d.tip_px);
      true_tip = view.truth.tip_px;
      mean_std += d.tip_std_px / kGrabs;
    }
    Eigen::Vector2d mean = Eigen::Vector2d::Zero();
    for (const Eigen::Vector2d& t : tips) mean += t / kGrabs;
    double scatter2 = 0.0, spread = 0.0;
    for (const Eigen::Vector2d& t : tips) {
      scatter2 += (t - mean).squaredNorm() / (kGrabs - 1);
      spread = std::max(spread, (t - mean).norm());
    }
    const double scatter = std::sqrt(scatter2);
    std::printf(
        "%s over %d grabs: scatter %.4f px (1 sigma, radial), largest %.4f px from the "
        "mean; the detector's own tip_std %.4f px; mean off the truth by %.3f px\n",
        id, kGrabs, scatter, spread, mean_std, (mean - true_tip).norm());
    RecordProperty(std::string(id) + "_repeatability_px", std::to_string(scatter));
    EXPECT_LT(scatter, 0.03) << id;
    EXPECT_LT(spread, 0.06) << id;
    // The detector's precision estimate is of the right size (within a factor of three).
    EXPECT_GT(mean_std, scatter / 3.0) << id;
    EXPECT_LT(mean_std, scatter * 3.0) << id;
    EXPECT_LT((mean - true_tip).norm(), 0.3) << id;
  }
}

TEST(ToolTipDetectorTest, FailsWhenTheTipIsOutOfViewOrTheToolIsAway) {
  ToolCameraCell rig;
  // The tip 90 mm below the calibration area: under both views (they end about 58 mm below
  // it), the shaft coming down through them and ending inside them.
  rig.PlaceTool(
      ToolPose(kCalibrationArea + Eigen::Vector3d(0.0, 0.0, -90.0), Eigen::Vector3d::UnitX(), 0.0));
  for (const char* id : kToolCameras) {
    const ToolCameraCell::View view = rig.Grab(id);
    EXPECT_GT(view.truth.tip_px.y(), view.image.rows + 100.0) << id;
    const ToolTipDetection d = DetectToolTip(view.image, {});
    EXPECT_FALSE(d.found) << id;
    EXPECT_EQ(d.failure, ToolTipFailure::kTipOutOfView) << id << ": " << d.message;
    std::printf("tip below the view, %s: %s\n", id, d.message.c_str());
  }
  // The tool 150 mm up, out of both views altogether.
  rig.PlaceTool(
      ToolPose(kCalibrationArea + Eigen::Vector3d(0.0, 0.0, 150.0), Eigen::Vector3d::UnitX(), 0.0));
  for (const char* id : kToolCameras) {
    const ToolTipDetection d = DetectToolTip(rig.Grab(id).image, {});
    EXPECT_FALSE(d.found) << id;
    EXPECT_EQ(d.failure, ToolTipFailure::kNoTool) << id << ": " << d.message;
    std::printf("tool away, %s: %s\n", id, d.message.c_str());
  }
}

TEST(ToolTipDetectorTest, FailsWithTheTipAtTheImageBorderAndFindsItJustInside) {
  ToolCameraCell rig;
  sim::MockCell& cell = rig.cell();
  const sim::PinholeCamera camera = cell.Truth().camera_intrinsics("tool_a");
  const Eigen::Isometry3d T_camera_world = cell.Truth().T_world_camera("tool_a").inverse();
  // The height at which a tip below the calibration area projects to image row `v` in tool_a.
  auto height_for_row = [&](double v) {
    double lo = kCalibrationArea.z() - 150.0, hi = kCalibrationArea.z();
    for (int i = 0; i < 60; ++i) {
      const double z = 0.5 * (lo + hi);
      const Eigen::Vector3d tip(kCalibrationArea.x(), kCalibrationArea.y(), z);
      (camera.Project(T_camera_world * tip)->y() > v ? lo : hi) = z;
    }
    return 0.5 * (lo + hi);
  };
  const int last_row = camera.height - 1;
  for (const double row : {last_row + 0.0, last_row - 1.5, last_row + 4.0, last_row - 12.0}) {
    const Eigen::Vector3d tip(kCalibrationArea.x(), kCalibrationArea.y(), height_for_row(row));
    rig.PlaceTool(ToolPose(tip, Eigen::Vector3d::UnitX(), 0.0));
    const ToolCameraCell::View view = rig.Grab("tool_a");
    const ToolTipDetection d = DetectToolTip(view.image, {});
    if (d.found) {
      std::printf("tip at row %.2f of %d in tool_a: found, error %.3f px\n", view.truth.tip_px.y(),
                  camera.height, (d.tip_px - view.truth.tip_px).norm());
    } else {
      std::printf("tip at row %.2f of %d in tool_a: %s\n", view.truth.tip_px.y(), camera.height,
                  d.message.c_str());
    }
    EXPECT_NEAR(view.truth.tip_px.y(), row, 0.5);
    if (row > last_row - 3.0) {
      EXPECT_FALSE(d.found) << "row " << row;
      EXPECT_EQ(d.failure, ToolTipFailure::kTipOutOfView) << d.message;
    } else {
      ASSERT_TRUE(d.found) << d.message;
      EXPECT_LT((d.tip_px - view.truth.tip_px).norm(), 0.3);
    }
  }
}

// --- Direct renders with the mock cell's camera and tool (as MockCell builds its cameras). ---

struct ToolCameraModel {
  sim::PinholeCamera camera;
  Eigen::Isometry3d T_world_camera;
  sim::SilhouetteSettings silhouette;
  sim::ToolGeometry tool;
};

ToolCameraModel MockToolCamera(const char* id, double zoom) {
  const sim::MockCellConfig config;
  for (const sim::MockCameraConfig& c : config.cameras) {
    if (c.id != id) continue;
    PtzSettings ptz = c.settings.initial_ptz;
    ptz.zoom = zoom;
    return {c.settings.intrinsics.Zoomed(ptz.zoom),
            sim::PtzCameraPose(sim::LookAt(c.eye_mm, c.look_at_mm, c.up), ptz),
            c.settings.silhouette, config.tool};
  }
  throw std::logic_error(std::string("no camera ") + id);
}

cv::Mat Render(const ToolCameraModel& m, const std::optional<Eigen::Isometry3d>& T_world_tool,
               std::uint64_t seed) {
  return sim::RenderToolSilhouette(m.camera, m.T_world_camera, m.tool, T_world_tool, m.silhouette,
                                   seed);
}

// `T_world_tool` moved along the camera's image x axis until its tip projects to column `u`.
Eigen::Isometry3d AtColumn(const ToolCameraModel& m, Eigen::Isometry3d T_world_tool, double u) {
  const Eigen::Vector3d start = T_world_tool.translation();
  const Eigen::Vector3d right = m.T_world_camera.linear().col(0);
  double lo = -200.0, hi = 200.0;  // mm
  for (int i = 0; i < 60; ++i) {
    const double mid = 0.5 * (lo + hi);
    T_world_tool.translation() = start + mid * right;
    (Project(m.camera, m.T_world_camera, T_world_tool).tip_px.x() < u ? lo : hi) = mid;
  }
  return T_world_tool;
}

TEST(ToolTipDetectorTest, FindsTheTipPointingUpLyingSidewaysAndWhollyInView) {
  struct Case {
    const char* name;
    double zoom;
    Eigen::Isometry3d T_world_tool;
  };
  const ToolCameraModel at_zoom_2 = MockToolCamera("tool_a", 2.0);
  // Pointing up: the tool enters from the bottom of the image.
  Eigen::Isometry3d up = Eigen::Isometry3d::Identity();
  up.translation() = kCalibrationArea + Eigen::Vector3d(0.0, 10.0, 10.0);
  // Lying along world y (across tool_a's view), tip towards -y: it enters from the side.
  Eigen::Isometry3d sideways = Eigen::Isometry3d::Identity();
  sideways.linear() =
      Eigen::AngleAxisd(0.5 * kPi, Eigen::Vector3d::UnitX()).toRotationMatrix();  // z -> -y
  sideways.translation() = kCalibrationArea + Eigen::Vector3d(0.0, -20.0, -10.0);
  const std::vector<Case> cases = {
      {"pointing up", 2.0, up},
      {"sideways", 2.0, sideways},
      // Zoom 1: the 72 mm tool is wholly in view, its shaft's flat end too.
      {"wholly in view, 30 deg", 1.0,
       ToolPose(kCalibrationArea + Eigen::Vector3d(0.0, 20.0, 0.0), Eigen::Vector3d::UnitX(),
                30.0)},
      {"wholly in view, pointing up", 1.0, up},
      // Pointing down with the shaft's edge on the left border all the way up: the screen
      // estimate must not take the tool for the screen there.
      {"shaft along the left border", 2.0,
       AtColumn(at_zoom_2, ToolPose(kCalibrationArea, Eigen::Vector3d::UnitX(), 0.0), 36.0)},
  };
  Timing timing;
  for (const Case& c : cases) {
    const ToolCameraModel m = c.zoom == 2.0 ? at_zoom_2 : MockToolCamera("tool_a", c.zoom);
    const Truth truth = Project(m.camera, m.T_world_camera, c.T_world_tool);
    const ToolTipDetection d = TimedDetect(Render(m, c.T_world_tool, 3), timing);
    ASSERT_TRUE(d.found) << c.name << ": " << d.message;
    const double error = (d.tip_px - truth.tip_px).norm();
    std::printf("%-28s tip (%7.2f, %7.2f) px, error %.3f px, axis %.2f deg off\n", c.name,
                truth.tip_px.x(), truth.tip_px.y(), error, AngleDeg(d.axis_direction, truth.axis));
    EXPECT_LT(error, 0.3) << c.name;
    EXPECT_LT(AngleDeg(d.axis_direction, truth.axis), 2.0) << c.name;
  }
}

TEST(ToolTipDetectorTest, FailsWithTheTipAtASideBorderAndFindsItJustInside) {
  const ToolCameraModel m = MockToolCamera("tool_a", 2.0);
  // The tool lying along world y, tip towards -y: in tool_a it enters from the right and points
  // left (image u grows with world y there). Tilted 10 deg so that its flanks are not aligned
  // with the pixel grid.
  Eigen::Isometry3d lying = Eigen::Isometry3d::Identity();
  lying.linear() = (Eigen::AngleAxisd(DegToRad(10.0), Eigen::Vector3d::UnitX()) *
                    Eigen::AngleAxisd(0.5 * kPi, Eigen::Vector3d::UnitX()))
                       .toRotationMatrix();  // tool z -> about -y
  lying.translation() = kCalibrationArea + Eigen::Vector3d(0.0, 0.0, -10.0);
  for (const double column : {0.0, -6.0, 2.0, 12.0}) {
    const Eigen::Isometry3d T_world_tool = AtColumn(m, lying, column);
    const Truth truth = Project(m.camera, m.T_world_camera, T_world_tool);
    const ToolTipDetection d = DetectToolTip(Render(m, T_world_tool, 8), {});
    std::printf("tip at column %.2f: %s", truth.tip_px.x(), d.found ? "found" : d.message.c_str());
    if (d.found) std::printf(", error %.3f px", (d.tip_px - truth.tip_px).norm());
    std::printf("\n");
    if (column < 3.0) {
      EXPECT_FALSE(d.found) << "column " << column;
      EXPECT_EQ(d.failure, ToolTipFailure::kTipOutOfView) << d.message;
    } else {
      ASSERT_TRUE(d.found) << d.message;
      EXPECT_LT((d.tip_px - truth.tip_px).norm(), 0.3);
    }
  }
}

TEST(ToolTipDetectorTest, FailsForNoToolABluntToolAndANeedleThinCone) {
  const ToolCameraModel m = MockToolCamera("tool_b", 2.0);
  // The vignetted screen without a tool, and images with nothing like one.
  for (const auto& [name, image] : std::vector<std::pair<const char*, cv::Mat>>{
           {"empty screen", Render(m, std::nullopt, 4)},
           {"uniform grey", cv::Mat(1024, 1280, CV_8UC1, cv::Scalar(128))},
           {"black", cv::Mat(1024, 1280, CV_8UC1, cv::Scalar(0))},
           {"empty matrix", cv::Mat()}}) {
    const ToolTipDetection d = DetectToolTip(image, {});
    EXPECT_FALSE(d.found) << name;
    EXPECT_EQ(d.failure, ToolTipFailure::kNoTool) << name << ": " << d.message;
    std::printf("%s: %s\n", name, d.message.c_str());
  }
  // A tool with a flat end (a 0.5 mm cone), wholly in view at zoom 1: no tip.
  ToolCameraModel blunt = MockToolCamera("tool_b", 1.0);
  blunt.tool.cone_length_mm = 0.5;
  const ToolTipDetection flat = DetectToolTip(
      Render(blunt, ToolPose(kCalibrationArea, Eigen::Vector3d::UnitY(), 20.0), 5), {});
  EXPECT_FALSE(flat.found);
  EXPECT_EQ(flat.failure, ToolTipFailure::kNoCone) << flat.message;
  std::printf("blunt tool: %s\n", flat.message.c_str());
  // A cone 3 deg wide (150 mm long, 4 mm radius): the flanks are too near parallel to meet
  // in a well-defined point.
  ToolCameraModel needle = MockToolCamera("tool_b", 1.0);
  needle.tool.cone_length_mm = 150.0;
  needle.tool.shaft_length_mm = 20.0;
  const ToolTipDetection thin =
      DetectToolTip(Render(needle,
                           ToolPose(kCalibrationArea + Eigen::Vector3d(-85.0, 0.0, 0.0),
                                    Eigen::Vector3d::UnitY(), 90.0),
                           6),
                    {});
  EXPECT_FALSE(thin.found);
  EXPECT_EQ(thin.failure, ToolTipFailure::kFlanksParallel) << thin.message;
  std::printf("needle-thin cone: %s\n", thin.message.c_str());
}

TEST(ToolTipDetectorTest, FailsOnTooFewEdgePointsAndTooLargeResiduals) {
  const ToolCameraModel m = MockToolCamera("tool_a", 2.0);
  const cv::Mat image = Render(m, ToolPose(kCalibrationArea, Eigen::Vector3d::UnitX(), 0.0), 7);
  ToolTipDetectorSettings settings;
  settings.min_edge_points = 500;  // more than the cone's flanks are long
  ToolTipDetection d = DetectToolTip(image, settings);
  EXPECT_EQ(d.failure, ToolTipFailure::kTooFewEdgePoints) << d.message;
  EXPECT_THAT(d.message, HasSubstr("min_edge_points 500"));
  // Heavy sensor noise (40 grey levels): the edges scatter beyond the residual limit.
  cv::Mat noisy = image.clone();
  cv::Mat noise(image.size(), CV_16SC1);
  cv::RNG rng(11);
  rng.fill(noise, cv::RNG::NORMAL, 0.0, 40.0);
  cv::Mat widened;
  image.convertTo(widened, CV_16SC1);
  widened += noise;
  widened.convertTo(noisy, CV_8UC1);
  d = DetectToolTip(noisy, {});
  std::printf("noise 40 grey levels: %s (%s)\n", d.found ? "found" : "not found",
              d.message.c_str());
  EXPECT_FALSE(d.found);
  EXPECT_THAT(d.failure, ::testing::AnyOf(ToolTipFailure::kResidualsTooLarge,
                                          ToolTipFailure::kTooFewEdgePoints));
  // A tight residual limit on the clean image.
  settings = {};
  settings.max_residual_rms_px = 0.001;
  d = DetectToolTip(image, settings);
  EXPECT_EQ(d.failure, ToolTipFailure::kResidualsTooLarge) << d.message;
}

TEST(ToolTipDetectorTest, ThrowsForInvalidSettingsAndOtherImageTypes) {
  const cv::Mat grey(64, 64, CV_8UC1, cv::Scalar(200));
  auto message = [&](const ToolTipDetectorSettings& s, const cv::Mat& image) {
    try {
      DetectToolTip(image, s);
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("no throw");
  };
  ToolTipDetectorSettings s;
  s.flank_start_fraction = 0.9;
  EXPECT_THAT(message(s, grey), HasSubstr("flank_start_fraction must be in (0, "
                                          "flank_end_fraction = 0.85), got 0.9"));
  s = {};
  s.min_contrast = -1.0;
  EXPECT_THAT(message(s, grey), HasSubstr("min_contrast must be in (0, 255] grey levels, got -1"));
  s = {};
  s.refinement_iterations = 0;
  EXPECT_THAT(message(s, grey), HasSubstr("refinement_iterations must be >= 1, got 0"));
  s = {};
  s.min_opening_angle_rad = std::nan("");
  EXPECT_THAT(message(s, grey), HasSubstr("min_opening_angle_rad"));
  EXPECT_THAT(message({}, cv::Mat(64, 64, CV_8UC3)),
              HasSubstr("CV_8UC1 (8-bit grey), got CV_8UC3"));
  EXPECT_THAT(message({}, cv::Mat(64, 64, CV_16UC1)), HasSubstr("got CV_16UC1"));
}

}  // namespace
}  // namespace cellsrv::vision
