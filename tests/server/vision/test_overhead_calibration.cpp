// The overhead camera's table calibration.
//
// On the mock cell (images it renders): the robot presents its tool, level, at the planned grid
// in the camera's view; the tip is detected in each image against a background image, and the
// camera fitted to the pixels and the tip positions; then table points mapped from their true
// pixels are compared with the truth, over the field of view, inside and outside the region the
// calibration covered, and where parts are placed. The arm is inaccurate (its nominal kinematics
// are some 0.5 mm off), so the fit is made twice: to the TRUE tip positions (the camera part:
// detection and model) and to the NOMINAL ones the controller reports (what the arm's error does
// to it), the latter also against the robot's own coordinates for a tool pointing down.
//
// All of that is one test: CTest runs every test in a process of its own, and the images are the
// slow part (some 0.3 s each). The other tests are fast: synthetic cameras for the fit, a few
// renders for the detector's failures.

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <memory>
#include <optional>
#include <random>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "cellsrv/drivers/sim/mock_cell.h"
#include "cellsrv/drivers/units.h"
#include "cellsrv/vision/overhead_calibration.h"

namespace cellsrv::vision {
namespace {

// ---------------------------------------------------------------------------------------------
// The mock cell with its robot and overhead camera ready.

class OverheadRig {
 public:
  OverheadRig() : cell_(sim::MockCellConfig{}) {  // the deployed mock cell's defaults
    sim::SimRobot& robot = cell_.robot();
    robot.Configure();
    robot.Activate();
    // The server's tool calibration: the physical tool, to some 0.05 mm.
    Pose tool = robot.Truth().physical_T_wrist_tool();
    tool.position_mm += Eigen::Vector3d(0.03, -0.03, 0.03);
    robot.SetTool(tool);
    camera().Configure();
    camera().Activate();
    T_world_camera_ = cell_.Truth().T_world_camera("overhead");
    intrinsics_ = cell_.Truth().camera_intrinsics("overhead");
  }

  sim::MockCell& cell() { return cell_; }
  sim::SimRobot& robot() { return cell_.robot(); }
  sim::SimCamera& camera() { return cell_.camera("overhead"); }
  const sim::PinholeCamera& intrinsics() const { return intrinsics_; }

  void MoveAndSettle(const Pose& T_base_tool) {
    robot().MoveJointsToPose(T_base_tool, JointMotion{0.5, 0.5});
    ASSERT_TRUE(robot().WaitMotionDone(std::chrono::seconds(30)));
    cell_.clock().SleepFor(robot().settle_time());
  }

  // The background: the arm parked behind its base, the tool and its shadow out of view.
  cv::Mat GrabBackground() {
    Pose park;
    park.position_mm = Eigen::Vector3d(-250.0, 0.0, 300.0);
    park.orientation = Eigen::AngleAxisd(kPi, Eigen::Vector3d::UnitY());
    MoveAndSettle(park);
    return camera().Grab().image;
  }

  // True projection of a base point.
  std::optional<Eigen::Vector2d> TruePixel(const Eigen::Vector3d& p_base) const {
    return intrinsics_.Project(T_world_camera_.inverse() * (cell_.Truth().T_world_base() * p_base));
  }

  // Where the true ray of `pixel` meets the table (z = 0), in base.
  Eigen::Vector2d TrueTablePoint(const Eigen::Vector2d& pixel) const {
    const Eigen::Vector3d ray = T_world_camera_.linear() * intrinsics_.Unproject(pixel);
    const Eigen::Vector3d eye = T_world_camera_.translation();
    const Eigen::Vector3d p_world = eye + (-eye.z() / ray.z()) * ray;
    return (cell_.Truth().T_world_base().inverse() * p_world).head<2>();
  }

  // The robot's own coordinates of a table point: where the controller says the tool tip is when
  // the physical tip is at `q_base` with the tool pointing down. First order: the arm's error is
  // smooth, so its value at the nominal solution for q_base is the one at the true solution to
  // well under a micrometre.
  std::optional<Eigen::Vector2d> RobotCoordinates(const Eigen::Vector2d& q_base) {
    Pose down;
    down.position_mm = Eigen::Vector3d(q_base.x(), q_base.y(), 0.0);
    down.orientation = Eigen::AngleAxisd(kPi, Eigen::Vector3d::UnitY());
    const ReachabilityResult ik = robot().CheckReachable(down);
    if (!ik.reachable) return std::nullopt;
    const Eigen::Vector3d nominal =
        (robot().nominal_kinematics().ForwardKinematics(ik.joints) * robot().tool().ToIsometry())
            .translation();
    const Eigen::Vector3d physical =
        (robot().Truth().TrueForwardKinematics(ik.joints).ToIsometry() *
         robot().Truth().physical_T_wrist_tool().ToIsometry())
            .translation();
    return q_base + (nominal - physical).head<2>();
  }

 private:
  sim::MockCell cell_;
  Eigen::Isometry3d T_world_camera_ = Eigen::Isometry3d::Identity();
  sim::PinholeCamera intrinsics_;
};

// One presentation: where the controller says the tip is, where it physically is, what the
// camera made of it.
struct Presented {
  OverheadPresentation plan;
  Eigen::Vector3d nominal_tip = Eigen::Vector3d::Zero();  // base, the controller's report
  Eigen::Vector3d true_tip = Eigen::Vector3d::Zero();     // base, the physical tip
  Eigen::Vector2d true_pixel = Eigen::Vector2d::Zero();   // its true projection
  OverheadTipDetection detection;
};

std::vector<OverheadObservation> Observations(const std::vector<Presented>& presented,
                                              bool true_positions) {
  std::vector<OverheadObservation> out;
  for (const Presented& p : presented) {
    if (!p.detection.ok()) continue;
    out.push_back({p.detection.tip_px, true_positions ? p.true_tip : p.nominal_tip,
                   p.detection.covariance_px2});
  }
  return out;
}

// Errors of table points mapped from pixels [mm].
struct TableErrors {
  int points = 0;
  double rms_mm = 0.0;
  double max_mm = 0.0;
  Eigen::Vector2d mean_mm = Eigen::Vector2d::Zero();

  void Add(const Eigen::Vector2d& d) {
    ++points;
    max_mm = std::max(max_mm, d.norm());
    mean_mm += d;
    rms_mm += d.squaredNorm();
  }
  void Finish() {
    if (points == 0) return;
    rms_mm = std::sqrt(rms_mm / points);
    mean_mm /= points;
  }
  // RMS about the mean: what is not a constant offset.
  double spread_mm() const {
    return std::sqrt(std::max(0.0, rms_mm * rms_mm - mean_mm.squaredNorm()));
  }
  std::string Describe() const {
    char text[160];
    std::snprintf(text, sizeof(text),
                  "%4d points: RMS %.3f mm, max %.3f mm, mean (%+.3f, %+.3f), about the mean %.3f",
                  points, rms_mm, max_mm, mean_mm.x(), mean_mm.y(), spread_mm());
    return text;
  }
};

struct Evaluation {
  TableErrors inside;       // within the convex hull of the calibration pixels
  TableErrors outside;      // the rest of the field of view
  TableErrors part_region;  // where parts are placed
};

// Table points over the image on a 40 px grid, mapped from their true pixels, against the truth
// (or against the robot's coordinates).
Evaluation Evaluate(OverheadRig& rig, const OverheadCameraModel& model,
                    const std::vector<OverheadObservation>& observations, bool robot_coordinates) {
  std::vector<cv::Point2f> pixels, hull;
  for (const auto& o : observations) {
    pixels.emplace_back(static_cast<float>(o.pixel.x()), static_cast<float>(o.pixel.y()));
  }
  cv::convexHull(pixels, hull);
  Evaluation e;
  for (double v = 12.0; v < 1024.0; v += 40.0) {
    for (double u = 20.0; u < 1280.0; u += 40.0) {
      const Eigen::Vector2d pixel(u, v);
      const Eigen::Vector2d truth = rig.TrueTablePoint(pixel);
      Eigen::Vector2d reference = truth;
      if (robot_coordinates) {
        const auto r = rig.RobotCoordinates(truth);
        if (!r) continue;
        reference = *r;
      }
      const Eigen::Vector2d d = model.PixelToTable(pixel) - reference;
      const cv::Point2f at(static_cast<float>(u), static_cast<float>(v));
      (cv::pointPolygonTest(hull, at, false) >= 0 ? e.inside : e.outside).Add(d);
      // Parts sit around (450, 0) +- 40 mm and are some 300 x 200 mm in plan.
      if (std::abs(truth.x() - 450.0) <= 190.0 && std::abs(truth.y()) <= 140.0) {
        e.part_region.Add(d);
      }
    }
  }
  e.inside.Finish();
  e.outside.Finish();
  e.part_region.Finish();
  return e;
}

TEST(OverheadCalibrationOnTheMockCell, PresentedToolTipsCalibrateTheTableToTheArmsAccuracy) {
  const auto start = std::chrono::steady_clock::now();
  OverheadRig rig;
  const cv::Mat background = rig.GrabBackground();
  std::vector<Presented> presented;
  int rendered = 0;
  for (const OverheadPresentation& p : PlanOverheadPresentations()) {
    if (!rig.robot().CheckReachable(p.T_base_tool).reachable) continue;
    // A shortcut for the run time: a tip out of view is a grab that finds nothing in a cell.
    const auto pixel = rig.TruePixel(p.T_base_tool.position_mm);
    if (!pixel || pixel->x() < 0 || pixel->y() < 0 || pixel->x() > 1279 || pixel->y() > 1023) {
      continue;
    }
    rig.MoveAndSettle(p.T_base_tool);
    const CameraFrame frame = rig.camera().Grab();
    ++rendered;
    Presented shown;
    shown.plan = p;
    shown.nominal_tip = rig.robot().ReadState().T_base_tool.position_mm;
    shown.true_tip = rig.robot().Truth().T_base_tool().position_mm;
    shown.true_pixel = *rig.TruePixel(shown.true_tip);
    shown.detection = DetectOverheadTip(frame.image, background);
    presented.push_back(shown);
  }
  const double collect_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  std::printf("%d presentations rendered and detected in %.1f s\n", rendered, collect_s);

  // --- The detector against the true projection of the tip. ---
  int detected = 0;
  std::vector<double> across_abs;
  double sum_along = 0.0, sum_across = 0.0;
  for (const Presented& p : presented) {
    const OverheadTipDetection& d = p.detection;
    if (!d.ok()) {
      std::printf("  no tip at (%.0f, %.0f, %.0f): %s: %s\n", p.plan.T_base_tool.position_mm.x(),
                  p.plan.T_base_tool.position_mm.y(), p.plan.T_base_tool.position_mm.z(),
                  ToString(d.failure), d.message.c_str());
      // Out of view or beside its shadow: the only reasons a presented tool may be refused.
      EXPECT_TRUE(d.failure == OverheadTipFailure::kAtImageBorder ||
                  d.failure == OverheadTipFailure::kNotIsolated ||
                  d.failure == OverheadTipFailure::kPoorEdgeFit ||
                  d.failure == OverheadTipFailure::kTooFewEdgePoints ||
                  d.failure == OverheadTipFailure::kAmbiguous ||
                  d.failure == OverheadTipFailure::kNoApex)
          << ToString(d.failure);
      continue;
    }
    ++detected;
    const Eigen::Vector2d e = d.tip_px - p.true_pixel;
    const Eigen::Vector2d n(-d.axis_direction.y(), d.axis_direction.x());
    const double along = e.dot(d.axis_direction), across = e.dot(n);
    sum_along += along * along;
    sum_across += across * across;
    across_abs.push_back(std::abs(across));
  }
  ASSERT_GT(detected, 0);
  std::sort(across_abs.begin(), across_abs.end());
  const double rms_along = std::sqrt(sum_along / detected);
  const double rms_across = std::sqrt(sum_across / detected);
  const double across_p90 = across_abs[across_abs.size() * 9 / 10];
  std::printf(
      "detector: %d of %zu presentations; tip error along the axis RMS %.3f px, across RMS "
      "%.3f px (90 %% below %.3f px, max %.3f px)\n",
      detected, presented.size(), rms_along, rms_across, across_p90, across_abs.back());
  RecordProperty("presentations", static_cast<int>(presented.size()));
  RecordProperty("detected", detected);
  RecordProperty("tip_rms_across_px", std::to_string(rms_across));
  RecordProperty("tip_rms_along_px", std::to_string(rms_along));
  // The shadow refuses some presentations (near where the camera looks along the lamp's light);
  // the rest must be measured well.
  EXPECT_GE(detected, static_cast<int>(presented.size()) / 2);
  EXPECT_GE(detected, 60);
  EXPECT_LT(rms_across, 0.2);
  EXPECT_LT(across_p90, 0.2);
  EXPECT_LT(rms_along, 1.2);

  // --- The camera part: the fit to the true tip positions. ---
  const auto true_observations = Observations(presented, true);
  const OverheadCalibrationResult true_fit = FitOverheadCamera(true_observations);
  ASSERT_TRUE(true_fit.ok()) << ToString(true_fit.failure) << ": " << true_fit.message;
  const Evaluation t = Evaluate(rig, true_fit.model, true_observations, false);
  const sim::PinholeCamera& k = rig.intrinsics();
  std::printf(
      "fit to the true tips: %d of %zu inliers, %.3f px RMS (%.2f sigma), %.3f mm RMS at "
      "the points, condition %.1f, %d iterations\n"
      "  fx %.2f (true %.2f) fy %.2f (%.2f) cx %.2f (%.2f) cy %.2f (%.2f) k1 %.4f (%.4f) "
      "k2 %.4f (%.4f)\n"
      "  table vs truth: inside  %s\n                  outside %s\n"
      "                  parts   %s\n",
      true_fit.num_inliers, true_observations.size(), true_fit.rms_px, true_fit.rms_normalised,
      true_fit.rms_mm, true_fit.condition_number, true_fit.iterations, true_fit.model.fx, k.fx,
      true_fit.model.fy, k.fy, true_fit.model.cx, k.cx, true_fit.model.cy, k.cy, true_fit.model.k1,
      k.k1, true_fit.model.k2, k.k2, t.inside.Describe().c_str(), t.outside.Describe().c_str(),
      t.part_region.Describe().c_str());
  RecordProperty("true_fit_inside_max_mm", std::to_string(t.inside.max_mm));
  RecordProperty("true_fit_part_region_max_mm", std::to_string(t.part_region.max_mm));
  EXPECT_GE(true_fit.num_inliers, static_cast<int>(true_observations.size()) * 9 / 10);
  EXPECT_LT(t.inside.max_mm, 0.3);
  EXPECT_LT(t.part_region.max_mm, 0.3);
  EXPECT_LT(t.inside.rms_mm, 0.15);
  EXPECT_LT(t.outside.rms_mm, 0.3);

  // --- What the arm does to it: the fit to the nominal tip positions. ---
  Eigen::Vector3d arm_mean = Eigen::Vector3d::Zero();
  double arm_sum = 0.0, pair_sum = 0.0, pair_max = 0.0;
  int arm_n = 0, pairs = 0;
  for (std::size_t i = 0; i < presented.size(); ++i) {
    const Presented& p = presented[i];
    if (!p.detection.ok()) continue;
    const Eigen::Vector3d e = p.nominal_tip - p.true_tip;
    arm_mean += e;
    arm_sum += e.squaredNorm();
    ++arm_n;
    // The azimuths of one grid point: one nominal tip, two arm configurations.
    if (i + 1 < presented.size() && presented[i + 1].plan.point == p.plan.point) {
      const Presented& q = presented[i + 1];
      const double d = (e - (q.nominal_tip - q.true_tip)).norm();
      pair_sum += d * d;
      pair_max = std::max(pair_max, d);
      ++pairs;
    }
  }
  arm_mean /= arm_n;
  const auto nominal_observations = Observations(presented, false);
  OverheadFitSettings nominal_settings;
  // The arm's error differs by 0.5 to 0.9 mm between configurations at one point (below).
  nominal_settings.point_sigma_mm = 0.3;
  const OverheadCalibrationResult nominal_fit =
      FitOverheadCamera(nominal_observations, nominal_settings);
  ASSERT_TRUE(nominal_fit.ok()) << ToString(nominal_fit.failure) << ": " << nominal_fit.message;
  const Evaluation n = Evaluate(rig, nominal_fit.model, nominal_observations, false);
  const Evaluation r = Evaluate(rig, nominal_fit.model, nominal_observations, true);
  std::printf(
      "the arm's error at the presented tips: RMS %.3f mm, mean (%+.3f, %+.3f, %+.3f) mm; "
      "between the two configurations of a point: RMS %.3f mm, max %.3f mm\n"
      "fit to the nominal tips: %d of %zu inliers, %.3f px RMS (%.2f sigma)\n"
      "  table vs truth: inside  %s\n                  outside %s\n"
      "                  parts   %s\n"
      "  table vs the robot's coordinates (tool pointing down):\n"
      "                  inside  %s\n                  outside %s\n"
      "                  parts   %s\n",
      std::sqrt(arm_sum / arm_n), arm_mean.x(), arm_mean.y(), arm_mean.z(),
      std::sqrt(pair_sum / std::max(pairs, 1)), pair_max, nominal_fit.num_inliers,
      nominal_observations.size(), nominal_fit.rms_px, nominal_fit.rms_normalised,
      n.inside.Describe().c_str(), n.outside.Describe().c_str(), n.part_region.Describe().c_str(),
      r.inside.Describe().c_str(), r.outside.Describe().c_str(), r.part_region.Describe().c_str());
  RecordProperty("nominal_fit_inside_rms_mm", std::to_string(n.inside.rms_mm));
  RecordProperty("nominal_fit_part_region_max_mm", std::to_string(n.part_region.max_mm));
  // The arm's floor: its error, averaged over the presented configurations, stays in the model,
  // nearly as a constant offset. With this cell's arm: 0.28 mm RMS and 0.36 mm at most where
  // parts go (0.05 mm of it not a constant offset), 0.47 mm at most over the calibrated view;
  // other arms (cell seeds 1, 2, 3) give 0.16 to 0.6 mm RMS where parts go, the offset always
  // within the arm's RMS error and the rest below 0.25 mm RMS.
  EXPECT_LT(n.part_region.rms_mm, 0.4);
  EXPECT_LT(n.part_region.spread_mm(), 0.25);
  EXPECT_LT(n.inside.spread_mm(), 0.3);
  EXPECT_LT(n.part_region.mean_mm.norm(), std::sqrt(arm_sum / arm_n));
  // The robot's own coordinates differ between configurations by as much as the arm's error:
  // for a tool pointing down they are some 0.5 to 0.8 mm from the map.
  EXPECT_LT(r.part_region.rms_mm, 1.2);

  // --- The model's blob keeps it exactly. ---
  const OverheadCameraModel back = OverheadCameraModel::Deserialize(true_fit.model.Serialize());
  for (const Eigen::Vector2d& pixel : {Eigen::Vector2d(3.0, 5.0), Eigen::Vector2d(640.5, 511.0),
                                       Eigen::Vector2d(1276.0, 1020.0)}) {
    EXPECT_EQ(back.PixelToTable(pixel), true_fit.model.PixelToTable(pixel));
  }

  // --- Points in one plane do not tell depth: the lower layer alone. ---
  std::vector<OverheadObservation> one_layer;
  for (const auto& o : true_observations) {
    if (o.point_base.z() < 150.0) one_layer.push_back(o);
  }
  const OverheadCalibrationResult flat = FitOverheadCamera(one_layer);
  EXPECT_EQ(flat.failure, OverheadFitFailure::kDegenerate) << flat.message;

  const double total_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  std::printf("total %.1f s\n", total_s);
  RecordProperty("run_time_s", std::to_string(total_s));
}

// ---------------------------------------------------------------------------------------------
// The detector's failures, on a few renders.

TEST(DetectOverheadTipTest, RefusesBadImagesAndScenesWithoutAPresentedTool) {
  OverheadRig rig;
  const cv::Mat background = rig.GrabBackground();

  EXPECT_EQ(DetectOverheadTip(cv::Mat(), background).failure, OverheadTipFailure::kInvalidImage);
  EXPECT_EQ(DetectOverheadTip(background(cv::Rect(0, 0, 640, 512)).clone(), background).failure,
            OverheadTipFailure::kInvalidImage);
  cv::Mat colour;
  cv::cvtColor(background, colour, cv::COLOR_GRAY2BGR);
  EXPECT_EQ(DetectOverheadTip(colour, colour).failure, OverheadTipFailure::kInvalidImage);

  // The tool out of view: another frame of the parked arm (only the noise differs).
  const OverheadTipDetection empty = DetectOverheadTip(rig.camera().Grab().image, background);
  EXPECT_EQ(empty.failure, OverheadTipFailure::kNoTool) << empty.message;
  EXPECT_FALSE(empty.message.empty());

  // The tool pointing straight down under the camera: seen end-on, no cone shows.
  Pose down;
  down.position_mm = Eigen::Vector3d(450.0, 0.0, 150.0);
  down.orientation = Eigen::AngleAxisd(kPi, Eigen::Vector3d::UnitY());
  rig.MoveAndSettle(down);
  const OverheadTipDetection end_on = DetectOverheadTip(rig.camera().Grab().image, background);
  EXPECT_EQ(end_on.failure, OverheadTipFailure::kNoApex) << end_on.message;

  // Presented as planned it is found; in a crop that cuts its shaft it is refused.
  OverheadPresentationSettings one;
  one.x_min_mm = one.x_max_mm = 550.0;
  one.y_min_mm = one.y_max_mm = 200.0;
  one.heights_mm = {100.0};
  one.azimuth_offsets_rad = {0.25 * kPi};
  rig.MoveAndSettle(PlanOverheadPresentations(one).front().T_base_tool);
  const cv::Mat image = rig.camera().Grab().image;
  const OverheadTipDetection found = DetectOverheadTip(image, background);
  ASSERT_TRUE(found.ok()) << found.message;
  const auto truth = rig.TruePixel(rig.robot().Truth().T_base_tool().position_mm);
  EXPECT_LT((found.tip_px - *truth).norm(), 2.0);
  const cv::Rect crop(static_cast<int>(found.tip_px.x()) - 30,
                      static_cast<int>(found.tip_px.y()) - 30, 60, 60);
  const OverheadTipDetection cut = DetectOverheadTip(image(crop).clone(), background(crop).clone());
  EXPECT_EQ(cut.failure, OverheadTipFailure::kAtImageBorder) << cut.message;

  OverheadTipDetectorSettings bad;
  bad.station_step_px = 0.0;
  EXPECT_THROW(DetectOverheadTip(background, background, bad), std::invalid_argument);
}

// ---------------------------------------------------------------------------------------------
// The fit on synthetic cameras.

// A camera like the mock cell's overhead one, looking down at the table from 1 m.
OverheadCameraModel SyntheticCamera() {
  OverheadCameraModel m;
  m.width = 1280;
  m.height = 1024;
  m.fx = 1400.0;
  m.fy = 1402.0;
  m.cx = 641.0;
  m.cy = 509.0;
  m.k1 = -0.05;
  m.k2 = 0.01;
  Eigen::Isometry3d T_base_camera = Eigen::Isometry3d::Identity();
  T_base_camera.linear() = (Eigen::AngleAxisd(0.01, Eigen::Vector3d::UnitX()) *
                            Eigen::AngleAxisd(kPi, Eigen::Vector3d::UnitY()) *
                            Eigen::AngleAxisd(0.5 * kPi, Eigen::Vector3d::UnitZ()))
                               .toRotationMatrix();
  T_base_camera.translation() = Eigen::Vector3d(452.0, -3.0, 1000.0);
  m.T_camera_base = T_base_camera.inverse();
  return m;
}

// Points on a grid at the given heights, seen by `camera` with Gaussian pixel noise.
std::vector<OverheadObservation> SyntheticObservations(const OverheadCameraModel& camera,
                                                       const std::vector<double>& heights,
                                                       double noise_px, std::uint32_t seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> noise(0.0, noise_px);
  std::vector<OverheadObservation> out;
  for (const double z : heights) {
    for (double x = 75.0; x <= 825.0; x += 75.0) {
      for (double y = -450.0; y <= 450.0; y += 75.0) {
        const Eigen::Vector3d p(x, y, z);
        const auto pixel = camera.Project(p);
        if (!pixel || pixel->x() < 0 || pixel->y() < 0 || pixel->x() > 1279 || pixel->y() > 1023) {
          continue;
        }
        const Eigen::Vector2d noisy = *pixel + Eigen::Vector2d(noise(rng), noise(rng));
        const double variance = noise_px > 0.0 ? noise_px * noise_px : 1.0;
        out.push_back({noisy, p, Eigen::Matrix2d(variance * Eigen::Matrix2d::Identity())});
      }
    }
  }
  return out;
}

double WorstTableError(const OverheadCameraModel& fitted, const OverheadCameraModel& truth) {
  double worst = 0.0;
  for (double v = 0.0; v < 1024.0; v += 64.0) {
    for (double u = 0.0; u < 1280.0; u += 64.0) {
      const Eigen::Vector2d pixel(u, v);
      worst = std::max(worst, (fitted.PixelToTable(pixel) - truth.PixelToTable(pixel)).norm());
    }
  }
  return worst;
}

TEST(FitOverheadCameraTest, RecoversAnExactCamera) {
  const OverheadCameraModel truth = SyntheticCamera();
  const auto observations = SyntheticObservations(truth, {100.0, 250.0}, 0.0, 1);
  const OverheadCalibrationResult fit = FitOverheadCamera(observations);
  ASSERT_TRUE(fit.ok()) << fit.message;
  EXPECT_TRUE(fit.converged);
  EXPECT_LT(fit.rms_px, 1e-6);
  EXPECT_NEAR(fit.model.fx, truth.fx, 1e-4);
  EXPECT_NEAR(fit.model.fy, truth.fy, 1e-4);
  EXPECT_NEAR(fit.model.k1, truth.k1, 1e-8);
  EXPECT_NEAR(fit.model.k2, truth.k2, 1e-8);
  EXPECT_LT((fit.model.CameraCentre() - truth.CameraCentre()).norm(), 1e-4);
  EXPECT_LT(WorstTableError(fit.model, truth), 1e-5);
  EXPECT_GT(fit.condition_number, 1.0);
  EXPECT_EQ(fit.residuals.size(), observations.size());
}

TEST(FitOverheadCameraTest, NoiseAveragesOutAndAnOutlierIsLeftOut) {
  const OverheadCameraModel truth = SyntheticCamera();
  auto observations = SyntheticObservations(truth, {100.0, 250.0}, 0.2, 2);
  observations[7].pixel += Eigen::Vector2d(6.0, -4.0);
  const OverheadCalibrationResult fit = FitOverheadCamera(observations);
  ASSERT_TRUE(fit.ok()) << fit.message;
  EXPECT_FALSE(fit.residuals[7].inlier);
  EXPECT_EQ(fit.num_inliers, static_cast<int>(observations.size()) - 1);
  EXPECT_NEAR(fit.rms_normalised, 1.0, 0.2);
  // 0.2 px of noise (0.14 mm) on some 140 points: the model to a few hundredths of a mm.
  EXPECT_LT(WorstTableError(fit.model, truth), 0.1);
  EXPECT_LT(fit.rms_mm, 0.3);
}

TEST(FitOverheadCameraTest, TheCentresCovarianceMatchesTheScatterOverSeeds) {
  const OverheadCameraModel truth = SyntheticCamera();
  const Eigen::Vector2d centre(639.5, 511.5);
  std::vector<Eigen::Vector2d> points;
  Eigen::Matrix2d predicted = Eigen::Matrix2d::Zero();
  constexpr int kSeeds = 40;
  for (int seed = 10; seed < 10 + kSeeds; ++seed) {
    const auto observations =
        SyntheticObservations(truth, {100.0, 250.0}, 0.2, static_cast<std::uint32_t>(seed));
    OverheadFitSettings settings;
    settings.point_sigma_mm = 0.0;  // the synthetic points are exact
    const OverheadCalibrationResult fit = FitOverheadCamera(observations, settings);
    ASSERT_TRUE(fit.ok()) << fit.message;
    points.push_back(fit.model.PixelToTable(centre));
    predicted += fit.centre_table_covariance_mm2 / kSeeds;
  }
  Eigen::Vector2d mean = Eigen::Vector2d::Zero();
  for (const auto& p : points) mean += p / kSeeds;
  double scatter = 0.0;
  for (const auto& p : points) scatter += (p - mean).squaredNorm() / (kSeeds - 1);
  const double predicted_mm = std::sqrt(predicted.trace());
  const double measured_mm = std::sqrt(scatter);
  std::printf("centre table point: predicted sigma %.4f mm, measured over %d seeds %.4f mm\n",
              predicted_mm, kSeeds, measured_mm);
  EXPECT_GT(predicted_mm, 0.0);
  EXPECT_GT(predicted_mm / measured_mm, 0.6);
  EXPECT_LT(predicted_mm / measured_mm, 1.6);
}

TEST(FitOverheadCameraTest, FailsWithAReasonForTooFewOrFlatOrBadPoints) {
  const OverheadCameraModel truth = SyntheticCamera();
  const auto observations = SyntheticObservations(truth, {100.0, 250.0}, 0.1, 3);

  const std::vector<OverheadObservation> few(observations.begin(), observations.begin() + 10);
  const OverheadCalibrationResult too_few = FitOverheadCamera(few);
  EXPECT_EQ(too_few.failure, OverheadFitFailure::kTooFewPoints);
  EXPECT_NE(too_few.message.find("10 observations"), std::string::npos) << too_few.message;

  const OverheadCalibrationResult flat =
      FitOverheadCamera(SyntheticObservations(truth, {100.0}, 0.1, 4));
  EXPECT_EQ(flat.failure, OverheadFitFailure::kDegenerate);
  EXPECT_NE(flat.message.find("coplanar"), std::string::npos) << flat.message;

  auto not_finite = observations;
  not_finite[3].point_base.x() = std::nan("");
  EXPECT_EQ(FitOverheadCamera(not_finite).failure, OverheadFitFailure::kInvalidInput);

  auto bad_covariance = observations;
  bad_covariance[2].covariance_px2 << 1.0, 2.0, 2.0, 1.0;  // not positive definite
  EXPECT_EQ(FitOverheadCamera(bad_covariance).failure, OverheadFitFailure::kInvalidInput);

  // Pixels 3 px off at random against a claimed 0.1 px: the model does not explain them.
  auto noisy = SyntheticObservations(truth, {100.0, 250.0}, 3.0, 5);
  for (auto& o : noisy) o.covariance_px2 = 0.01 * Eigen::Matrix2d::Identity();
  OverheadFitSettings strict;
  strict.outlier_rounds = 0;
  const OverheadCalibrationResult rough = FitOverheadCamera(noisy, strict);
  EXPECT_EQ(rough.failure, OverheadFitFailure::kResidualTooLarge) << rough.message;

  OverheadFitSettings bad;
  bad.max_iterations = 0;
  EXPECT_EQ(FitOverheadCamera(observations, bad).failure, OverheadFitFailure::kInvalidInput);
}

// ---------------------------------------------------------------------------------------------
// The model.

TEST(OverheadCameraModelTest, MapsPixelsToPlanesAndBack) {
  const OverheadCameraModel m = SyntheticCamera();
  for (const Eigen::Vector2d& xy : {Eigen::Vector2d(450.0, 0.0), Eigen::Vector2d(120.0, -340.0),
                                    Eigen::Vector2d(790.0, 330.0)}) {
    const Eigen::Vector2d pixel = m.TableToPixel(xy);
    EXPECT_LT((m.PixelToTable(pixel) - xy).norm(), 1e-9);
    // At a part's top height the same pixel sees a point nearer the camera's axis.
    const auto top = m.PixelToPlane(pixel, 48.0);
    ASSERT_TRUE(top.has_value());
    EXPECT_NEAR(top->z(), 48.0, 1e-9);
    EXPECT_LT((*m.Project(*top) - pixel).norm(), 1e-9);
    const Eigen::Vector3d c = m.CameraCentre();
    EXPECT_LT(
        ((*top - c).normalized() - (Eigen::Vector3d(xy.x(), xy.y(), 0.0) - c).normalized()).norm(),
        1e-12);
  }
  // Above the camera: the plane is behind it.
  EXPECT_FALSE(m.PixelToPlane({640.0, 512.0}, 2000.0).has_value());
  EXPECT_THROW(m.PixelToTable({std::nan(""), 3.0}), std::invalid_argument);
  EXPECT_FALSE(m.PixelRay({std::nan(""), 3.0}).has_value());
}

// FNV-1a as the blob's checksum is defined, to build blobs that are well formed but wrong.
std::uint32_t Fnv1a(const std::vector<std::uint8_t>& bytes, std::size_t n) {
  std::uint32_t hash = 2166136261u;
  for (std::size_t i = 0; i < n; ++i) {
    hash ^= bytes[i];
    hash *= 16777619u;
  }
  return hash;
}

void Reseal(std::vector<std::uint8_t>& blob) {
  const std::uint32_t sum = Fnv1a(blob, blob.size() - 4);
  for (int i = 0; i < 4; ++i) blob[blob.size() - 4 + i] = static_cast<std::uint8_t>(sum >> (8 * i));
}

TEST(OverheadCameraModelTest, SerialisesExactlyAndRejectsMalformedBlobs) {
  const OverheadCameraModel m = SyntheticCamera();
  const std::vector<std::uint8_t> blob = m.Serialize();
  EXPECT_EQ(blob.size(), 172u);
  const OverheadCameraModel back = OverheadCameraModel::Deserialize(blob);
  EXPECT_EQ(back.fx, m.fx);
  EXPECT_EQ(back.k2, m.k2);
  EXPECT_EQ(back.width, m.width);
  EXPECT_EQ(back.table_height_mm, m.table_height_mm);
  EXPECT_EQ(back.Serialize(), blob);
  EXPECT_EQ(back.T_camera_base.matrix(), m.T_camera_base.matrix());

  auto expect_rejected = [](const std::vector<std::uint8_t>& b, const std::string& why) {
    try {
      OverheadCameraModel::Deserialize(b);
      ADD_FAILURE() << "accepted a blob with " << why;
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find(why), std::string::npos) << e.what();
    }
  };
  expect_rejected(std::vector<std::uint8_t>(blob.begin(), blob.end() - 1), "171 bytes");
  auto magic = blob;
  magic[0] = 'X';
  expect_rejected(magic, "not an overhead camera model");
  auto version = blob;
  version[4] = 9;
  Reseal(version);
  expect_rejected(version, "version 9");
  auto corrupted = blob;
  corrupted[40] ^= 0x01;
  expect_rejected(corrupted, "checksum");
  auto no_focal = blob;  // fx = -1, well sealed
  const double minus_one = -1.0;
  std::uint64_t bits = 0;
  std::memcpy(&bits, &minus_one, sizeof(bits));
  for (int i = 0; i < 8; ++i) no_focal[16 + i] = static_cast<std::uint8_t>(bits >> (8 * i));
  Reseal(no_focal);
  expect_rejected(no_focal, "fx and fy must be positive");
  auto not_rotation = blob;  // R(0, 0) = 2
  for (int i = 0; i < 8; ++i) not_rotation[16 + 6 * 8 + i] = 0;
  not_rotation[16 + 6 * 8 + 7] = 0x40;
  Reseal(not_rotation);
  expect_rejected(not_rotation, "not a rotation matrix");
}

// ---------------------------------------------------------------------------------------------
// The plan.

TEST(PlanOverheadPresentationsTest, HoldsTheToolLevelPointingAwayFromTheBaseAtTwoAzimuths) {
  const auto plan = PlanOverheadPresentations();
  ASSERT_FALSE(plan.empty());
  ASSERT_EQ(plan.size() % 2, 0u);
  for (std::size_t i = 0; i < plan.size(); i += 2) {
    const Pose& a = plan[i].T_base_tool;
    const Pose& b = plan[i + 1].T_base_tool;
    EXPECT_EQ(plan[i].point, plan[i + 1].point);
    EXPECT_EQ(a.position_mm, b.position_mm);
    const double reach = a.position_mm.head<2>().norm();
    EXPECT_GE(reach, 200.0);
    EXPECT_LE(reach, 700.0);
    const Eigen::Vector2d away = a.position_mm.head<2>() / reach;
    for (const Pose* p : {&a, &b}) {
      const Eigen::Vector3d z = p->orientation * Eigen::Vector3d::UnitZ();
      EXPECT_NEAR(z.z(), 0.0, 1e-12);                                   // level
      EXPECT_NEAR(z.head<2>().dot(away), std::cos(0.25 * kPi), 1e-12);  // 45 deg off radial
    }
    const Eigen::Vector3d za = a.orientation * Eigen::Vector3d::UnitZ();
    const Eigen::Vector3d zb = b.orientation * Eigen::Vector3d::UnitZ();
    EXPECT_NEAR(za.dot(zb), 0.0, 1e-12);  // the two azimuths cross at right angles
  }
  std::vector<double> heights;
  heights.reserve(plan.size());
  for (const auto& p : plan) heights.push_back(p.T_base_tool.position_mm.z());
  std::sort(heights.begin(), heights.end());
  EXPECT_EQ(heights.front(), 100.0);
  EXPECT_EQ(heights.back(), 250.0);

  OverheadPresentationSettings unreachable;
  unreachable.min_reach_mm = 1000.0;
  unreachable.max_reach_mm = 1100.0;
  EXPECT_THROW(PlanOverheadPresentations(unreachable), std::invalid_argument);
  OverheadPresentationSettings bad_step;
  bad_step.step_mm = 0.0;
  EXPECT_THROW(PlanOverheadPresentations(bad_step), std::invalid_argument);
}

}  // namespace
}  // namespace cellsrv::vision
