#pragma once

// The calibration procedures' requests and results in the core's units (mm, rad), and where
// the calibration artefacts are (the configuration's [calibration] table). The procedures
// themselves are Cell operations (server/cell/src/calibration_*.cpp): they move the robot,
// collect paired scans or camera images and hand them to the pure algorithms of
// server/calibration and server/vision; see docs/calibration.md.

#include <cstdint>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Geometry>

#include "cellsrv/calibration/ball_matching.h"
#include "cellsrv/calibration/tool_tip.h"
#include "cellsrv/drivers/pose.h"
#include "cellsrv/drivers/units.h"
#include "cellsrv/storage/calibration_repository.h"

namespace cellsrv {

/// What the integrator set up for the calibrations (the configuration's [calibration]): where
/// the artefacts are in the base frame, roughly (the procedures measure them exactly), and the
/// mounting drawings the procedures start from.
struct CalibrationSetup {
  /// The tooling ball's centre [mm], within 10 mm.
  Eigen::Vector3d ball_center_mm = Eigen::Vector3d(350.0, -250.0, 60.0);
  double ball_diameter_mm = 25.4;  ///< [mm]
  /// Where to bring the tool tip so that both tool cameras see it [mm], within 5 mm. Beside the
  /// ball, one look-ahead behind its centre (the laser's view of the ball minus the tool tip, at
  /// the reference orientation): the tool's calibration poses are then ball matching's.
  Eigen::Vector3d tool_station_mm = Eigen::Vector3d(330.0, -250.0, 60.0);
  /// The two tool cameras and the overhead camera (driver ids).
  std::string tool_camera_a = "tool_a";
  std::string tool_camera_b = "tool_b";
  std::string overhead_camera = "overhead";
  /// Where the overhead calibration parks the tool tip, out of the overhead camera's view with
  /// its shadow, for the background image [mm]; the tool points down there.
  Eigen::Vector3d overhead_park_mm = Eigen::Vector3d(-250.0, 0.0, 300.0);
  /// Height of the table top in the base frame [mm] (parts and the overhead mapping lie on it).
  double table_height_mm = 0.0;
  /// The scanner's mounting drawing, T_wrist_laser: where ball matching starts from.
  Pose laser_drawing{Eigen::Vector3d(20.0, 0.0, 45.0), Eigen::Quaterniond::Identity()};
  /// The tool's drawing, T_wrist_tool: where the tool calibration starts from.
  Pose tool_drawing{Eigen::Vector3d(0.0, 0.0, 150.0), Eigen::Quaterniond::Identity()};
};

/// The orientation the work uses and the calibrations start from: the laser (and tool) looking
/// straight down (flange z along -Z of the base), the flange's x (the direction of travel, the
/// laser's sweep direction) along +X of the base.
Eigen::Matrix3d ReferenceFlangeOrientation();

/// The flange orientations both calibrations turn through after the reference (ball matching's
/// translation stage about the ball, the tool's final rotations about its tip): tilts of the view
/// by `max_tilt_rad` about horizontal axes and turns about the vertical (the headings a path
/// takes), in an order that keeps any prefix well conditioned; the first `count` (at most
/// kMaxCalibrationOrientations). One set for both, so that both absorb the same part of the
/// arm's absolute error (docs/calibration.md "Where the calibrations are made").
inline constexpr int kMaxCalibrationOrientations = 15;
std::vector<Eigen::Matrix3d> CalibrationOrientations(int count, double max_tilt_rad);

struct LaserCalibrationRequest {
  std::string calibration_id;  ///< Empty: generated.
  std::string display_name;
  std::optional<Eigen::Vector3d> ball_center_mm;  ///< Unset: CalibrationSetup's.
  std::optional<double> ball_diameter_mm;         ///< Unset: CalibrationSetup's.
  /// Where the iteration starts; unset: CalibrationSetup::laser_drawing.
  std::optional<Pose> initial_T_wrist_laser;
  int field_positions = 5;               ///< 3 to 9.
  int orientations = 9;                  ///< 3 to 16, the reference included.
  double max_tilt_rad = DegToRad(15.0);  ///< (0, 45 deg].
  double sweep_speed_mm_per_s = 10.0;    ///< [1, 50].
  double scanner_rate_hz = 500.0;        ///< [50, the scanner's maximum].
  bool keep_current = false;             ///< Store without activating.
};

/// One sweep as made: its data (for re-solving in an evaluation) and its place in the scanner's
/// sequence.
struct LaserSweepRecord {
  std::string stage;  ///< "locate", "orientation" or "translation".
  std::uint64_t first_sequence = 0;
  std::uint64_t last_sequence = 0;
  std::int64_t unpaired_profiles = 0;  ///< Profiles whose latched pose never came (left out).
  calibration::BallSweep sweep;
};

struct LaserCalibrationResult {
  storage::Calibration calibration;  ///< As stored.
  calibration::BallMatchingResult solution;
  /// Every sweep but the locating one, in the order made; solution.sweeps matches it.
  std::vector<LaserSweepRecord> sweeps;
  /// The sweep that found the ball with the drawing's mounting.
  LaserSweepRecord locate_sweep;
  Eigen::Isometry3d initial_T_wrist_laser = Eigen::Isometry3d::Identity();
  /// How far the first orientation estimate was from the start [deg]; above a degree the
  /// orientation sweeps were made again with it (and the others planned with it).
  double replanned_after_deg = 0.0;
};

struct ToolCalibrationRequest {
  std::string calibration_id;  ///< Empty: generated.
  std::string display_name;
  std::optional<Eigen::Vector3d> station_mm;  ///< Unset: CalibrationSetup's.
  /// The first estimate of the tip; unset: CalibrationSetup::tool_drawing.
  std::optional<Pose> initial_T_wrist_tool;
  int small_rotations = 4;                    ///< 3 to 12.
  double small_rotation_rad = DegToRad(5.0);  ///< [1, 10 deg].
  /// The final rotations about the tip: CalibrationOrientations(large_rotations,
  /// large_rotation_rad), the laser calibration's set.
  int large_rotations = 8;                     ///< 3 to kMaxCalibrationOrientations.
  double large_rotation_rad = DegToRad(15.0);  ///< [10, 45 deg].
  double servo_tolerance_px = 0.1;             ///< [0.02, 2].
  bool keep_current = false;                   ///< Store without activating or SetTool.
};

/// One servoed pose of the tool calibration.
struct ToolServoPose {
  std::string stage;  ///< "coarse" or "fine".
  Eigen::Isometry3d T_base_wrist = Eigen::Isometry3d::Identity();
  int iterations = 0;
  std::vector<double> pixel_error_px;  ///< Per camera, at the end of the servo.
  double residual_mm = 0.0;            ///< In the final fit.
};

struct ToolCalibrationResult {
  storage::Calibration calibration;  ///< As stored.
  calibration::ToolTipFitResult fit;
  std::vector<ToolServoPose> poses;
  Eigen::Isometry3d initial_T_wrist_tool = Eigen::Isometry3d::Identity();
};

struct OverheadCalibrationRequest {
  std::string calibration_id;  ///< Empty: generated.
  std::string display_name;
  bool keep_current = false;
};

/// One presentation of the tool tip to the overhead camera, as made.
struct OverheadPresentationRecord {
  Pose T_base_tool;  ///< The commanded tool pose (the active tool calibration's tip).
  /// Where the controller says the tip was when the image was taken [mm, base].
  Eigen::Vector3d tip_mm = Eigen::Vector3d::Zero();
  int point = 0;  ///< The grid point (two presentations per point, at two azimuths).
  bool detected = false;
  std::string refused;  ///< Why the detector refused the image; empty when detected.
  Eigen::Vector2d tip_px = Eigen::Vector2d::Zero();
  /// The fit's residual in plan at the tip's height [mm]; 0 when not detected.
  double residual_mm = 0.0;
  bool inlier = false;
};

struct OverheadCalibrationResult {
  storage::Calibration calibration;  ///< As stored.
  std::vector<OverheadPresentationRecord> presentations;
  int detected = 0;
  int inliers = 0;
  double rms_residual_px = 0.0;
  double rms_residual_mm = 0.0;  ///< In plan at the tips' heights.
  double max_residual_mm = 0.0;
};

struct VerifyCalibrationRequest {
  /// The calibration to check; empty: the active one of `kind`.
  std::string calibration_id;
  std::optional<storage::CalibrationKind> kind;
  double tolerance_mm = 0.1;  ///< (0, 10].
};

struct VerifyCalibrationResult {
  std::string calibration_id;
  storage::CalibrationKind kind = storage::CalibrationKind::kLaser;
  bool holds = false;
  double drift_mm = 0.0;
  double tolerance_mm = 0.0;
  Eigen::Vector3d drift_vector_mm = Eigen::Vector3d::Zero();  ///< Laser: base; tool: flange.
  std::vector<storage::CalibrationFigure> figures;
  std::string summary;
};

}  // namespace cellsrv
