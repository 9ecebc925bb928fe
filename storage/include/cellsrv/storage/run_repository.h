#pragma once

// Runs: executions of a path on a localised part, with their tracking error.
//
// A run executes either a stored path (Run::path_id) or a path given in the request
// (Run::given_path_label and the given poses, e.g. from a CAD model), moved by the part pose.
//
// SQL (schema version 5): `runs` holds one row per run:
//   path_id            the stored path, NULL for a given path; then given_path_label says what
//                      the path is and given_poses holds its poses T_base_feature, packed like
//                      path_pose_chunks.data (56 bytes a pose: x_mm, y_mm, z_mm, qw, qx, qy, qz,
//                      little-endian doubles). CHECKs keep exactly one of the two.
//   localisation_id    the localisation whose pose the path was moved by, or NULL;
//   part_*             T_base_part; mode ('blended', 'point_to_point'); tool_source
//                      ('calibration', 'drawing') and tool_* (T_wrist_tool); speed_mm_per_s;
//                      status, status_message, produced_by, create_time_us; path_length_mm;
//                      first_profile_sequence, last_profile_sequence; cell_time_s;
//   summary columns    sample_count, mean_abs_error_mm, rms_error_mm, max_abs_error_mm,
//                      p50_abs_error_mm, p95_abs_error_mm (NULL without samples) and
//                      covered_length_mm;
//   the series         packed in three BLOBs of sample_count entries: tracking_error (16 bytes a
//                      sample: s_mm then error_mm, little-endian doubles), tracking_speeds
//                      (speed_mm_per_s, a little-endian double a sample) and tracking_sequences
//                      (the profile sequence, a little-endian int64 a sample).
// run_calibrations links a run to the calibrations in force. The view run_tracking_error
// (run_id, sample_index, s_mm, error_mm, speed_mm_per_s, profile_sequence) shows the series one
// row per sample, through the SQL functions sample_s(data, i), sample_error(data, i),
// sample_speed(data, i) and sample_sequence(data, i), e.g.
//   SELECT sample_index, error_mm, speed_mm_per_s FROM run_tracking_error
//     WHERE run_id = 'run-1' AND abs(error_mm) > 0.1;
// Runs stored before version 5 read back as blended runs of a stored path with tool_source
// calibration, an identity T_wrist_tool, speed 0 (unknown), no profiles, no cell time, path
// length 0, and speeds and profile sequences of 0 in every sample.

#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "cellsrv/drivers/pose.h"
#include "cellsrv/storage/database.h"
#include "cellsrv/storage/resources.h"

namespace cellsrv::storage {

/// How a run ended.
enum class RunStatus { kSucceeded, kFailed, kCancelled };

/// "succeeded", "failed" or "cancelled".
std::string_view ToString(RunStatus status);
/// The inverse of ToString. @throws InvalidArgumentError naming `field` for any other text.
RunStatus RunStatusFromString(std::string_view field, std::string_view text);

/// How the robot moved through the poses.
enum class RunMode {
  kBlended,       ///< Continuous motion, blending from pose to pose.
  kPointToPoint,  ///< Stopping at every pose.
};

/// "blended" or "point_to_point".
std::string_view ToString(RunMode mode);
/// The inverse of ToString. @throws InvalidArgumentError naming `field` for any other text.
RunMode RunModeFromString(std::string_view field, std::string_view text);

/// Where a run's T_wrist_tool came from.
enum class ToolSource {
  kCalibration,  ///< The tool calibration (listed in Run::calibration_ids).
  kDrawing,      ///< The tool's drawing (nominal dimensions).
};

/// "calibration" or "drawing".
std::string_view ToString(ToolSource source);
/// The inverse of ToString. @throws InvalidArgumentError naming `field` for any other text.
ToolSource ToolSourceFromString(std::string_view field, std::string_view text);

/// One tracking-error measurement.
struct TrackingErrorSample {
  double s_mm = 0.0;      ///< [mm] Arc length along the path where it was measured.
  double error_mm = 0.0;  ///< [mm] Distance of the tool tip from the feature there.
  /// [mm/s] Speed of the tool there; finite. 0 in runs stored before schema version 5.
  double speed_mm_per_s = 0.0;
  /// Sequence number of the scanner profile the sample was measured in; >= 0. 0 in runs stored
  /// before schema version 5.
  std::int64_t profile_sequence = 0;
  friend bool operator==(const TrackingErrorSample&, const TrackingErrorSample&) = default;
};

/// Statistics of |error_mm| over a run's samples, computed by Create.
struct TrackingErrorSummary {
  std::int64_t sample_count = 0;
  /// [mm] Absent (NULL in SQL) when there are no samples.
  std::optional<double> mean_abs_error_mm;
  std::optional<double> rms_error_mm;
  std::optional<double> max_abs_error_mm;
  /// [mm] The 50th and 95th percentiles of |error_mm| by the nearest-rank method: the k-th
  /// smallest |error_mm| with k = ceil(p / 100 * sample_count), so always one of the samples'
  /// values. Absent (NULL in SQL) when there are no samples.
  std::optional<double> p50_abs_error_mm;
  std::optional<double> p95_abs_error_mm;
  /// [mm] max(s_mm) - min(s_mm) over the samples: the stretch of path the samples cover; 0 with
  /// fewer than two samples.
  double covered_length_mm = 0.0;
};

/// One execution of a path. Exactly one of path_id (a stored path) and given_path_label (a path
/// given in the request, whose poses are passed to Create and read by LoadGivenPoses) is set.
struct Run {
  std::string id;  ///< Resource id, [a-z][a-z0-9-]{0,62}.
  /// The stored path executed; must exist. Empty when the path was given in the request.
  std::string path_id;
  /// What a given path is (e.g. "bracket.step, edge 12"); empty for a stored path.
  std::string given_path_label;
  /// The localisation whose pose the path was moved by; must exist. Absent for a part pose
  /// given in the request.
  std::optional<std::string> localisation_id;
  /// The part pose the path was moved by (mm, unit quaternion).
  Pose T_base_part;
  /// How the robot moved through the poses.
  RunMode mode = RunMode::kBlended;
  /// Where T_wrist_tool came from.
  ToolSource tool_source = ToolSource::kCalibration;
  /// The tool pose used, in the wrist (flange) frame (mm, unit quaternion).
  Pose T_wrist_tool;
  /// [mm/s] The commanded tool speed along the path; finite, >= 0 (0: unknown, for runs stored
  /// before schema version 5).
  double speed_mm_per_s = 0.0;
  /// The calibrations in force (tool, overhead camera, laser). Each must exist; returned sorted.
  std::vector<std::string> calibration_ids;
  RunStatus status = RunStatus::kSucceeded;
  /// Why it failed or was cancelled; may be empty.
  std::string status_message;
  /// What made it, normally the operation name. Required.
  std::string produced_by;
  /// [us since the Unix epoch, UTC] 0 on Create means "now".
  std::int64_t create_time_us = 0;
  /// [mm] Length of the poses executed (after moving by the part pose); finite, >= 0.
  double path_length_mm = 0.0;
  /// Sequence numbers of the run's first and last scanner profiles; 0 and 0 when it used none.
  /// first <= last, both at most INT64_MAX (SQLite INTEGER).
  std::uint64_t first_profile_sequence = 0;
  std::uint64_t last_profile_sequence = 0;
  /// [s] Cell time the run took; finite, >= 0.
  double cell_time_s = 0.0;
  /// Output only, computed from the samples by Create.
  TrackingErrorSummary tracking_error;
};

/// Runs stored in a Database. Same threading as the Database, which must outlive it.
class RunRepository {
 public:
  explicit RunRepository(Database& db) : db_(db) {}

  /// "runs/{id}".
  static std::string ResourceName(std::string_view id);

  /// Stores a finished run with its calibration links, its tracking-error series (in the order
  /// given) and, for a given path, its poses (T_base_feature, bit-exact) in one transaction, and
  /// returns the record as stored. Everything is validated before anything is written.
  /// @throws InvalidArgumentError naming the field, with the offending value, for a bad or
  ///   repeated id ("calibration_ids[i]" in the list); both or neither of path_id and
  ///   given_path_label set ("path_id" or "given_path_label"); given_poses set for a stored path
  ///   or empty for a given one ("given_poses"); a given pose with a non-finite component or a
  ///   non-unit quaternion ("given_poses[i]"); a bad localisation_id; a non-finite or non-unit
  ///   T_base_part or T_wrist_tool; a mode, tool_source or status outside the enum; a
  ///   non-finite or negative speed_mm_per_s, path_length_mm or cell_time_s; a
  ///   first_profile_sequence above last_profile_sequence or a sequence above INT64_MAX; a
  ///   sample with a non-finite s_mm, error_mm or speed_mm_per_s or a negative
  ///   profile_sequence ("samples[i]"); an empty produced_by.
  /// @throws NotFoundError if the path, the localisation or a calibration does not exist.
  /// @throws AlreadyExistsError if the id is taken.
  Run Create(const Run& run, std::span<const TrackingErrorSample> samples,
             std::span<const Pose> given_poses = {});

  /// @throws NotFoundError if there is no such run.
  Run Get(const std::string& id);

  /// Runs ordered by (create_time_us, id), optionally of one stored path only and/or moved by
  /// one localisation only.
  /// @throws InvalidArgumentError for a negative page_size, a bad page_token, path_id or
  ///   localisation_id.
  Page<Run> List(const PageRequest& request, const std::optional<std::string>& path_id = {},
                 const std::optional<std::string>& localisation_id = {});

  /// The run's series (s_mm, error_mm, speed_mm_per_s, profile_sequence), bit-exact as saved.
  /// @throws NotFoundError if there is no such run.
  std::vector<TrackingErrorSample> LoadTrackingError(const std::string& id);

  /// The poses of the run's given path, bit-exact as saved; empty for a run of a stored path.
  /// @throws NotFoundError if there is no such run.
  std::vector<Pose> LoadGivenPoses(const std::string& id);

  /// @throws NotFoundError if there is no such run.
  void Delete(const std::string& id);

 private:
  Database& db_;
};

}  // namespace cellsrv::storage
