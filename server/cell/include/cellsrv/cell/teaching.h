#pragma once

// Teaching's requests and results in the core's units (mm, rad): the edge models, learned from
// a laser profile and kept in storage (docs/teaching.md). The algorithms are server/teaching's;
// the Cell picks the profile (given, or the scanner's latest), stores and loads.

#include <chrono>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Geometry>

#include "cellsrv/drivers/pose.h"
#include "cellsrv/drivers/profile_scanner.h"
#include "cellsrv/storage/edge_model_repository.h"
#include "cellsrv/storage/path_repository.h"
#include "cellsrv/teaching/edge_model.h"
#include "cellsrv/teaching/fine_path.h"

namespace cellsrv {

struct CreateEdgeModelRequest {
  std::string edge_model_id;  ///< Empty: generated ("edge-YYYYMMDD-HHMMSS[-N]").
  std::string display_name;   ///< Empty: the id.
  teaching::EdgeType type = teaching::EdgeType::kFillet;
  /// The region of the profile holding the feature [mm, laser y]; y_max > y_min.
  double region_y_min_mm = 0.0;
  double region_y_max_mm = 0.0;
  std::optional<Profile> profile;  ///< Unset: the scanner's latest.
};

/// A stored edge model with its parsed form.
struct EdgeModelRecord {
  storage::EdgeModel stored;
  teaching::EdgeModel model;
  /// The sample profile (empty in List results, which leave it out).
  Profile sample;
};

struct LocateEdgeRequest {
  std::string edge_model_id;
  std::optional<Profile> profile;  ///< Unset: the scanner's latest.
  /// Search window in laser y [mm]; unset: the whole profile.
  std::optional<double> search_y_min_mm;
  std::optional<double> search_y_max_mm;
};

struct LocateEdgeResult {
  teaching::EdgeLocateResult located;
  std::uint64_t profile_sequence = 0;
};

/// Automatic coarse teaching, stop and look: from a start pose, step along the feature by
/// `spacing_mm`, predicting the next point from the recent ones and turning the laser plane
/// perpendicular to the predicted tangent; stop when the feature is lost, the path closes on
/// itself or `max_length_mm` is reached.
struct CoarseTeachRequest {
  std::string path_id;  ///< Empty: generated ("coarse-YYYYMMDD-HHMMSS[-N]").
  std::string display_name;
  std::string edge_model_id;  ///< Required.
  /// Where the laser first looks, as a tool pose; unset: where the robot is.
  std::optional<Pose> start_T_base_tool;
  /// +1: travel along the laser's +x; -1: along its -x.
  int direction = 1;
  double spacing_mm = 10.0;       ///< [1, 50].
  double max_length_mm = 2000.0;  ///< (0, 10000].
  /// Speed of the steps between looks (joint moves: the laser measures only at rest, and a
  /// straight line through a bend's turn can cross a wrist singularity), (0, 1] of each
  /// joint's maximum.
  double step_speed_fraction = 0.25;
  /// Where several candidates fit: false, the one nearest to the prediction; true, ask the
  /// operator through the teaching session named after the operation (ChooseCandidate).
  bool ask_on_ambiguity = false;
};

/// One point of a coarse path as it was seen.
struct CoarsePathPoint {
  Eigen::Vector3d position_mm = Eigen::Vector3d::Zero();  ///< Base, nominal coordinates.
  Eigen::Vector3d normal = Eigen::Vector3d::UnitZ();      ///< Out of the surface.
  std::uint64_t profile_sequence = 0;
  Eigen::Isometry3d T_base_wrist = Eigen::Isometry3d::Identity();  ///< Latched (nominal).
  double score = 0.0;
  int candidates = 0;  ///< More than 1: resolved by the nearest to the prediction.
  /// How far the point was from the prediction [mm] (0 for the first).
  double prediction_error_mm = 0.0;
};

struct CoarseTeachResult {
  storage::Path path;  ///< As stored (kCoarse).
  std::vector<CoarsePathPoint> points;
  /// Why it stopped: "feature lost", "path closed", "length limit", "out of reach".
  std::string stop_reason;
  std::string stop_detail;  ///< The figures behind it.
  double length_mm = 0.0;
  double cell_time_s = 0.0;  ///< Cell time of the whole teach.
};

/// Fine teaching (docs/teaching.md "Fine paths"): the laser follows a coarse path with its plane
/// perpendicular to it, every profile is located and taken into the base frame through its own
/// latched pose and the active laser calibration, and the points become a fine path
/// (teaching::BuildFinePath).
struct FineTeachRequest {
  std::string path_id;  ///< Empty: generated ("fine-YYYYMMDD-HHMMSS[-N]").
  std::string display_name;
  std::string coarse_path_id;  ///< Required; a coarse path.
  /// false: continuous blended motion, scanner free-running, paired scans. true: steps of
  /// look_spacing_mm, a snapshot at rest each.
  bool stop_and_look = false;
  /// +1: the laser's x along the path (its travel direction), -1: against it; as the coarse
  /// path was taught, so that the profile shows the feature as the edge model learned it.
  int direction = 1;
  double speed_mm_per_s = 10.0;  ///< Continuous: of the laser's feature point, (0, 100].
  double rate_hz = 500.0;        ///< Continuous: (0, the scanner's maximum].
  double look_spacing_mm = 0.5;  ///< Stop and look: [0.1, 10].
  /// Smoothing and resampling; smoothing_mm 0: 2 mm (continuous) or 8 look spacings.
  teaching::FinePathSettings path;
};

struct FineTeachResult {
  storage::Path path;  ///< As stored (kFine).
  std::string coarse_path_id;
  std::uint64_t first_sequence = 0;  ///< Of the pass's profiles.
  std::uint64_t last_sequence = 0;
  std::int64_t profile_count = 0;
  std::int64_t paired_count = 0;
  std::int64_t unpaired_count = 0;  ///< Left out: their pose did not arrive in time.
  std::int64_t dropped_count = 0;   ///< Lost by the scanner's buffer during the pass.
  std::int64_t located_count = 0;
  std::int64_t not_located_count = 0;
  teaching::FinePathResult fine;  ///< The builder's figures (its poses are the path's).
  CellDuration max_pose_delay{0};
  double cell_time_s = 0.0;       ///< The whole teach, approach included.
  double measuring_time_s = 0.0;  ///< The measuring motion alone.
};

/// Manual teaching (docs/teaching.md "Manual teaching"): a session keeps the operator's looks
/// at the feature and the points recorded from them, in the server's memory, until it is
/// finished into a coarse path or deleted.
struct SessionCandidate {
  teaching::EdgeCandidate candidate;                      ///< In the laser plane.
  Eigen::Vector3d position_mm = Eigen::Vector3d::Zero();  ///< Base frame.
  Eigen::Vector3d normal = Eigen::Vector3d::UnitZ();      ///< Base frame, out of the surface.
};

struct SessionLook {
  std::uint64_t profile_sequence = 0;
  teaching::EdgeStatus status = teaching::EdgeStatus::kNotFound;
  std::string message;
  std::vector<SessionCandidate> candidates;  ///< Best first.
  /// The candidate a record takes; -1 while an ambiguous look waits for a choice, or when
  /// nothing was found.
  int chosen = -1;
  Pose T_base_tool;  ///< Latched with the profile (nominal).
  Eigen::Isometry3d T_base_laser = Eigen::Isometry3d::Identity();
};

enum class RecordOrientation {
  kFeature,  ///< x along the path's tangent (from the recorded points), z into the surface.
  kTool,     ///< The tool's orientation at the look.
};

struct RecordedPoint {
  Eigen::Vector3d position_mm = Eigen::Vector3d::Zero();
  Eigen::Vector3d normal = Eigen::Vector3d::UnitZ();
  std::uint64_t profile_sequence = 0;
  double score = 0.0;
  RecordOrientation orientation = RecordOrientation::kFeature;
  /// Relative to that orientation, about its x, then y, then z [rad].
  Eigen::Vector3d rotation_rad = Eigen::Vector3d::Zero();
  Eigen::Quaterniond tool_orientation = Eigen::Quaterniond::Identity();
};

struct TeachingSession {
  std::string id;
  std::string edge_model_id;
  std::string laser_calibration_id;
  std::vector<RecordedPoint> points;
  std::optional<SessionLook> last_look;
  std::chrono::system_clock::time_point create_time;
};

struct AlignSensorRequest {
  std::string session_id;
  double pass_half_length_mm = 4.0;  ///< [1, 20].
  /// true: only turn (the feature keeps its place in the laser plane); false: also move it to
  /// the edge model's sample place.
  bool keep_position = false;
};

struct AlignSensorResult {
  Eigen::Vector3d tangent = Eigen::Vector3d::UnitX();  ///< Base frame, towards the laser's +x.
  int points_used = 0;
  double line_rms_mm = 0.0;
  /// The turn, as a rotation vector's components about the laser's y and z [rad].
  double rotation_y_rad = 0.0;
  double rotation_z_rad = 0.0;
  Pose T_base_tool;  ///< Where it ended.
  SessionLook look;  ///< The look there.
};

struct RecordPointRequest {
  std::string session_id;
  RecordOrientation orientation = RecordOrientation::kFeature;
  Eigen::Vector3d rotation_rad = Eigen::Vector3d::Zero();  ///< Each within +-pi.
};

struct FinishedSession {
  storage::Path path;
  std::vector<Pose> poses;
};

}  // namespace cellsrv
