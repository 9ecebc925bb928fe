#pragma once

// Runs: executions of a path on a localised part, with their tracking error.
//
// SQL: `runs` holds the summary columns (sample_count, mean_abs_error_mm, rms_error_mm,
// max_abs_error_mm); the series is packed in runs.tracking_error (16 bytes a sample: s_mm then
// error_mm, little-endian doubles) and the view run_tracking_error (run_id, sample_index, s_mm,
// error_mm) shows it one row per sample (functions sample_s(data, i), sample_error(data, i)).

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

/// One tracking-error measurement.
struct TrackingErrorSample {
  double s_mm = 0.0;      ///< [mm] Arc length along the path where it was measured.
  double error_mm = 0.0;  ///< [mm] Distance of the tool tip from the feature there.
  friend bool operator==(const TrackingErrorSample&, const TrackingErrorSample&) = default;
};

/// Statistics of |error_mm| over a run's samples, computed by Create.
struct TrackingErrorSummary {
  std::int64_t sample_count = 0;
  /// [mm] Absent (NULL in SQL) when there are no samples.
  std::optional<double> mean_abs_error_mm;
  std::optional<double> rms_error_mm;
  std::optional<double> max_abs_error_mm;
};

struct Run {
  std::string id;  ///< Resource id, [a-z][a-z0-9-]{0,62}.
  /// The path executed. Required; must exist.
  std::string path_id;
  /// The part pose the path was moved by (mm, unit quaternion).
  Pose T_base_part;
  /// The calibrations in force (tool, overhead camera, laser). Each must exist; returned sorted.
  std::vector<std::string> calibration_ids;
  RunStatus status = RunStatus::kSucceeded;
  /// Why it failed or was cancelled; may be empty.
  std::string status_message;
  /// What made it, normally the operation name. Required.
  std::string produced_by;
  /// [us since the Unix epoch, UTC] 0 on Create means "now".
  std::int64_t create_time_us = 0;
  /// Output only, computed from the samples by Create.
  TrackingErrorSummary tracking_error;
};

/// Runs stored in a Database. Same threading as the Database, which must outlive it.
class RunRepository {
 public:
  explicit RunRepository(Database& db) : db_(db) {}

  /// "runs/{id}".
  static std::string ResourceName(std::string_view id);

  /// Stores a finished run with its tracking-error series (in the order given) and returns the
  /// record as stored.
  /// @throws InvalidArgumentError for a bad or repeated id, a non-finite or non-unit part pose,
  ///   a non-finite sample (field "samples[i]") or an empty produced_by.
  /// @throws NotFoundError if the path or a calibration does not exist.
  /// @throws AlreadyExistsError if the id is taken.
  Run Create(const Run& run, std::span<const TrackingErrorSample> samples);

  /// @throws NotFoundError if there is no such run.
  Run Get(const std::string& id);

  /// Runs ordered by (create_time_us, id), optionally of one path only.
  /// @throws InvalidArgumentError for a negative page_size, a bad page_token or path_id.
  Page<Run> List(const PageRequest& request, const std::optional<std::string>& path_id = {});

  /// The run's series, bit-exact as saved. @throws NotFoundError if there is no such run.
  std::vector<TrackingErrorSample> LoadTrackingError(const std::string& id);

  /// @throws NotFoundError if there is no such run.
  void Delete(const std::string& id);

 private:
  Database& db_;
};

}  // namespace cellsrv::storage
