#include "cellsrv/storage/run_repository.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <utility>

#include <fmt/format.h>
#include <fmt/ranges.h>
#include <sqlite3.h>

#include "cellsrv/storage/errors.h"
#include "cellsrv/storage/localisation_repository.h"
#include "cellsrv/storage/path_repository.h"
#include "pose_codec.h"
#include "repository_util.h"

namespace cellsrv::storage {
namespace {

using internal::ConnectionOf;
using internal::kPackedPoseBytes;
using internal::kPackedSampleBytes;
using internal::kPackedSequenceBytes;
using internal::kPackedSpeedBytes;
using internal::StatementUse;
using internal::Translated;

constexpr const char* kColumns =
    "id, path_id, given_path_label, localisation_id, part_x_mm, part_y_mm, part_z_mm, part_qw, "
    "part_qx, part_qy, part_qz, mode, tool_source, tool_x_mm, tool_y_mm, tool_z_mm, tool_qw, "
    "tool_qx, tool_qy, tool_qz, speed_mm_per_s, status, status_message, produced_by, "
    "create_time_us, path_length_mm, first_profile_sequence, last_profile_sequence, cell_time_s, "
    "sample_count, mean_abs_error_mm, rms_error_mm, max_abs_error_mm, p50_abs_error_mm, "
    "p95_abs_error_mm, covered_length_mm";
constexpr const char* kCalibrationIdsSql =
    "SELECT calibration_id FROM run_calibrations WHERE run_id = ? ORDER BY calibration_id";

constexpr auto kMaxSequence = static_cast<std::uint64_t>(std::numeric_limits<std::int64_t>::max());

std::optional<double> OptionalDouble(const SQLite::Statement& s, int column) {
  if (s.isColumnNull(column)) {
    return std::nullopt;
  }
  return s.getColumn(column).getDouble();
}

Run ReadRun(internal::Connection& connection, const SQLite::Statement& s) {
  Run r;
  r.id = s.getColumn(0).getString();
  r.path_id = s.getColumn(1).getString();  // "" for NULL (a given path).
  r.given_path_label = s.getColumn(2).getString();
  if (!s.isColumnNull(3)) {
    r.localisation_id = s.getColumn(3).getString();
  }
  r.T_base_part = internal::ReadPose(s, 4);
  r.mode = RunModeFromString("mode", s.getColumn(11).getString());
  r.tool_source = ToolSourceFromString("tool_source", s.getColumn(12).getString());
  r.T_wrist_tool = internal::ReadPose(s, 13);
  r.speed_mm_per_s = s.getColumn(20).getDouble();
  r.status = RunStatusFromString("status", s.getColumn(21).getString());
  r.status_message = s.getColumn(22).getString();
  r.produced_by = s.getColumn(23).getString();
  r.create_time_us = s.getColumn(24).getInt64();
  r.path_length_mm = s.getColumn(25).getDouble();
  r.first_profile_sequence = static_cast<std::uint64_t>(s.getColumn(26).getInt64());
  r.last_profile_sequence = static_cast<std::uint64_t>(s.getColumn(27).getInt64());
  r.cell_time_s = s.getColumn(28).getDouble();
  r.tracking_error.sample_count = s.getColumn(29).getInt64();
  r.tracking_error.mean_abs_error_mm = OptionalDouble(s, 30);
  r.tracking_error.rms_error_mm = OptionalDouble(s, 31);
  r.tracking_error.max_abs_error_mm = OptionalDouble(s, 32);
  r.tracking_error.p50_abs_error_mm = OptionalDouble(s, 33);
  r.tracking_error.p95_abs_error_mm = OptionalDouble(s, 34);
  r.tracking_error.covered_length_mm = s.getColumn(35).getDouble();
  r.calibration_ids = internal::ReadIds(connection, kCalibrationIdsSql, r.id);
  return r;
}

// The nearest-rank percentile `percent` of `sorted` (ascending, non-empty): the k-th smallest
// value with k = ceil(percent / 100 * n), at least 1. Integer arithmetic, so the rank is exact
// (migration 5 computes the same rank in SQL).
double NearestRank(const std::vector<double>& sorted, std::size_t percent) {
  const std::size_t rank = std::max<std::size_t>(1, (percent * sorted.size() + 99) / 100);
  return sorted[rank - 1];
}

TrackingErrorSummary ValidateAndSummarise(std::span<const TrackingErrorSample> samples) {
  TrackingErrorSummary summary;
  summary.sample_count = static_cast<std::int64_t>(samples.size());
  if (samples.empty()) {
    return summary;
  }
  double sum_abs = 0.0;
  double sum_squares = 0.0;
  double min_s = samples.front().s_mm;
  double max_s = min_s;
  std::vector<double> magnitudes(samples.size());
  for (std::size_t i = 0; i < samples.size(); ++i) {
    const TrackingErrorSample& sample = samples[i];
    if (!std::isfinite(sample.s_mm) || !std::isfinite(sample.error_mm) ||
        !std::isfinite(sample.speed_mm_per_s)) {
      const std::string field = fmt::format("samples[{}]", i);
      throw InvalidArgumentError(
          field, fmt::format("{} must be finite, got s_mm {}, error_mm {}, speed_mm_per_s {}",
                             field, sample.s_mm, sample.error_mm, sample.speed_mm_per_s));
    }
    if (sample.profile_sequence < 0) {
      const std::string field = fmt::format("samples[{}]", i);
      throw InvalidArgumentError(field, fmt::format("{} has profile_sequence {}; it must be >= 0",
                                                    field, sample.profile_sequence));
    }
    const double magnitude = std::abs(sample.error_mm);
    magnitudes[i] = magnitude;
    sum_abs += magnitude;
    sum_squares += magnitude * magnitude;
    min_s = std::min(min_s, sample.s_mm);
    max_s = std::max(max_s, sample.s_mm);
  }
  std::sort(magnitudes.begin(), magnitudes.end());
  const double n = static_cast<double>(samples.size());
  summary.mean_abs_error_mm = sum_abs / n;
  summary.rms_error_mm = std::sqrt(sum_squares / n);
  summary.max_abs_error_mm = magnitudes.back();
  summary.p50_abs_error_mm = NearestRank(magnitudes, 50);
  summary.p95_abs_error_mm = NearestRank(magnitudes, 95);
  summary.covered_length_mm = max_s - min_s;
  return summary;
}

// Exactly one of a stored path and a given one; the given poses exactly for a given path, each
// valid.
void ValidatePathSource(const Run& run, std::span<const Pose> given_poses) {
  const std::string name = RunRepository::ResourceName(run.id);
  if (!run.path_id.empty()) {
    ValidateResourceId("path_id", run.path_id);
    if (!run.given_path_label.empty()) {
      throw InvalidArgumentError(
          "given_path_label",
          fmt::format("{} names both path_id \"{}\" and given_path_label \"{}\"; a run executes "
                      "either a stored path or a given one",
                      name, run.path_id, run.given_path_label));
    }
    if (!given_poses.empty()) {
      throw InvalidArgumentError(
          "given_poses",
          fmt::format("given_poses of {} must be empty for a stored path (path_id \"{}\"), got "
                      "{} poses",
                      name, run.path_id, given_poses.size()));
    }
    return;
  }
  if (run.given_path_label.empty()) {
    throw InvalidArgumentError(
        "path_id", fmt::format("{} names neither path_id nor given_path_label; a run executes "
                               "either a stored path or a given one",
                               name));
  }
  if (given_poses.empty()) {
    throw InvalidArgumentError(
        "given_poses",
        fmt::format("given_poses of {} must hold at least one pose for the given path \"{}\"", name,
                    run.given_path_label));
  }
  for (std::size_t i = 0; i < given_poses.size(); ++i) {
    internal::ValidatePose(given_poses[i], [i] { return fmt::format("given_poses[{}]", i); });
  }
}

void ValidateEnums(const Run& run) {
  if (run.mode != RunMode::kBlended && run.mode != RunMode::kPointToPoint) {
    throw InvalidArgumentError("mode",
                               fmt::format("mode {} is not a run mode (blended, point_to_point)",
                                           static_cast<int>(run.mode)));
  }
  if (run.tool_source != ToolSource::kCalibration && run.tool_source != ToolSource::kDrawing) {
    throw InvalidArgumentError(
        "tool_source", fmt::format("tool_source {} is not a tool source (calibration, drawing)",
                                   static_cast<int>(run.tool_source)));
  }
  if (run.status != RunStatus::kSucceeded && run.status != RunStatus::kFailed &&
      run.status != RunStatus::kCancelled) {
    throw InvalidArgumentError(
        "status", fmt::format("status {} is not a run status (succeeded, failed, cancelled)",
                              static_cast<int>(run.status)));
  }
}

void ValidateProfileSequences(const Run& run) {
  for (const auto& [field, value] : {std::pair<std::string_view, std::uint64_t>(
                                         "first_profile_sequence", run.first_profile_sequence),
                                     std::pair<std::string_view, std::uint64_t>(
                                         "last_profile_sequence", run.last_profile_sequence)}) {
    if (value > kMaxSequence) {
      throw InvalidArgumentError(std::string(field), fmt::format("{} must be at most {}, got {}",
                                                                 field, kMaxSequence, value));
    }
  }
  if (run.first_profile_sequence > run.last_profile_sequence) {
    throw InvalidArgumentError(
        "first_profile_sequence",
        fmt::format("first_profile_sequence {} is above last_profile_sequence {}",
                    run.first_profile_sequence, run.last_profile_sequence));
  }
}

// Reads a BLOB column of `count` records of `record_bytes` each, or throws DatabaseError.
const std::uint8_t* SeriesBlob(const SQLite::Column& data, std::size_t count,
                               std::size_t record_bytes, const std::string& name,
                               std::string_view column) {
  if (static_cast<std::size_t>(data.getBytes()) != count * record_bytes) {
    throw DatabaseError(SQLITE_CORRUPT, fmt::format("{}: {} holds {} bytes for {} samples", name,
                                                    column, data.getBytes(), count));
  }
  return static_cast<const std::uint8_t*>(data.getBlob());
}

}  // namespace

std::string_view ToString(RunStatus status) {
  switch (status) {
    case RunStatus::kSucceeded:
      return "succeeded";
    case RunStatus::kFailed:
      return "failed";
    case RunStatus::kCancelled:
      return "cancelled";
  }
  throw std::logic_error("unknown RunStatus");
}

RunStatus RunStatusFromString(std::string_view field, std::string_view text) {
  for (RunStatus status : {RunStatus::kSucceeded, RunStatus::kFailed, RunStatus::kCancelled}) {
    if (ToString(status) == text) {
      return status;
    }
  }
  throw InvalidArgumentError(
      std::string(field),
      fmt::format("{} \"{}\" is not a run status (succeeded, failed, cancelled)", field, text));
}

std::string_view ToString(RunMode mode) {
  switch (mode) {
    case RunMode::kBlended:
      return "blended";
    case RunMode::kPointToPoint:
      return "point_to_point";
  }
  throw std::logic_error("unknown RunMode");
}

RunMode RunModeFromString(std::string_view field, std::string_view text) {
  for (RunMode mode : {RunMode::kBlended, RunMode::kPointToPoint}) {
    if (ToString(mode) == text) {
      return mode;
    }
  }
  throw InvalidArgumentError(
      std::string(field),
      fmt::format("{} \"{}\" is not a run mode (blended, point_to_point)", field, text));
}

std::string_view ToString(ToolSource source) {
  switch (source) {
    case ToolSource::kCalibration:
      return "calibration";
    case ToolSource::kDrawing:
      return "drawing";
  }
  throw std::logic_error("unknown ToolSource");
}

ToolSource ToolSourceFromString(std::string_view field, std::string_view text) {
  for (ToolSource source : {ToolSource::kCalibration, ToolSource::kDrawing}) {
    if (ToString(source) == text) {
      return source;
    }
  }
  throw InvalidArgumentError(
      std::string(field),
      fmt::format("{} \"{}\" is not a tool source (calibration, drawing)", field, text));
}

std::string RunRepository::ResourceName(std::string_view id) { return fmt::format("runs/{}", id); }

Run RunRepository::Create(const Run& run, std::span<const TrackingErrorSample> samples,
                          std::span<const Pose> given_poses) {
  ValidateResourceId("id", run.id);
  ValidatePathSource(run, given_poses);
  if (run.localisation_id.has_value()) {
    ValidateResourceId("localisation_id", *run.localisation_id);
  }
  internal::ValidatePose("T_base_part", run.T_base_part);
  internal::ValidatePose("T_wrist_tool", run.T_wrist_tool);
  ValidateEnums(run);
  internal::RequireFiniteNonNegative("speed_mm_per_s", run.speed_mm_per_s);
  internal::RequireFiniteNonNegative("path_length_mm", run.path_length_mm);
  internal::RequireFiniteNonNegative("cell_time_s", run.cell_time_s);
  ValidateProfileSequences(run);
  internal::ValidateIdList("calibration_ids", run.calibration_ids);
  internal::RequireNonEmpty("produced_by", run.produced_by);
  Run stored = run;
  stored.tracking_error = ValidateAndSummarise(samples);
  stored.create_time_us = internal::TimeOrNow(run.create_time_us);
  std::sort(stored.calibration_ids.begin(), stored.calibration_ids.end());
  const std::string name = ResourceName(stored.id);

  // Pack outside the transaction: the write lock is held only for the inserts.
  std::vector<double> flat;
  std::vector<double> speeds;
  std::vector<std::int64_t> sequences;
  flat.reserve(samples.size() * 2);
  speeds.reserve(samples.size());
  sequences.reserve(samples.size());
  for (const TrackingErrorSample& sample : samples) {
    flat.push_back(sample.s_mm);
    flat.push_back(sample.error_mm);
    speeds.push_back(sample.speed_mm_per_s);
    sequences.push_back(sample.profile_sequence);
  }
  std::vector<std::uint8_t> packed(samples.size() * kPackedSampleBytes);
  internal::EncodeDoubles(flat, packed.data());
  std::vector<std::uint8_t> packed_speeds(samples.size() * kPackedSpeedBytes);
  internal::EncodeDoubles(speeds, packed_speeds.data());
  std::vector<std::uint8_t> packed_sequences(samples.size() * kPackedSequenceBytes);
  internal::EncodeInt64s(sequences, packed_sequences.data());
  std::vector<std::uint8_t> packed_poses(given_poses.size() * kPackedPoseBytes);
  internal::EncodePoses(given_poses, packed_poses.data());

  auto& connection = ConnectionOf(db_);
  return Translated(fmt::format("creating {}", name), [&] {
    Transaction transaction(db_);
    if (internal::Exists(connection, "SELECT 1 FROM runs WHERE id = ?", stored.id)) {
      throw AlreadyExistsError(name);
    }
    if (!stored.path_id.empty()) {
      internal::RequireReferenced(connection, "SELECT 1 FROM paths WHERE id = ?", stored.path_id,
                                  PathRepository::ResourceName(stored.path_id), "path_id", name);
    }
    if (stored.localisation_id.has_value()) {
      internal::RequireReferenced(
          connection, "SELECT 1 FROM localisations WHERE id = ?", *stored.localisation_id,
          LocalisationRepository::ResourceName(*stored.localisation_id), "localisation_id", name);
    }
    {
      StatementUse s = connection.Use(
          "INSERT INTO runs (id, path_id, given_path_label, given_poses, localisation_id, "
          "part_x_mm, part_y_mm, part_z_mm, part_qw, part_qx, part_qy, part_qz, mode, "
          "tool_source, tool_x_mm, tool_y_mm, tool_z_mm, tool_qw, tool_qx, tool_qy, tool_qz, "
          "speed_mm_per_s, status, status_message, produced_by, create_time_us, path_length_mm, "
          "first_profile_sequence, last_profile_sequence, cell_time_s, sample_count, "
          "mean_abs_error_mm, rms_error_mm, max_abs_error_mm, p50_abs_error_mm, "
          "p95_abs_error_mm, covered_length_mm, tracking_error, tracking_speeds, "
          "tracking_sequences) "
          "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, "
          "?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)");
      s->bindNoCopy(1, stored.id);
      if (!stored.path_id.empty()) {
        s->bindNoCopy(2, stored.path_id);
      } else {
        internal::BindBlob(*s, 4, packed_poses);  // Non-empty: validated above.
      }
      s->bindNoCopy(3, stored.given_path_label);
      if (stored.localisation_id.has_value()) {
        s->bindNoCopy(5, *stored.localisation_id);
      }
      internal::BindPose(*s, 6, stored.T_base_part);
      internal::BindText(*s, 13, ToString(stored.mode));
      internal::BindText(*s, 14, ToString(stored.tool_source));
      internal::BindPose(*s, 15, stored.T_wrist_tool);
      s->bind(22, stored.speed_mm_per_s);
      internal::BindText(*s, 23, ToString(stored.status));
      s->bindNoCopy(24, stored.status_message);
      s->bindNoCopy(25, stored.produced_by);
      s->bind(26, stored.create_time_us);
      s->bind(27, stored.path_length_mm);
      s->bind(28, static_cast<std::int64_t>(stored.first_profile_sequence));
      s->bind(29, static_cast<std::int64_t>(stored.last_profile_sequence));
      s->bind(30, stored.cell_time_s);
      const TrackingErrorSummary& summary = stored.tracking_error;
      s->bind(31, summary.sample_count);
      if (summary.sample_count > 0) {
        s->bind(32, *summary.mean_abs_error_mm);
        s->bind(33, *summary.rms_error_mm);
        s->bind(34, *summary.max_abs_error_mm);
        s->bind(35, *summary.p50_abs_error_mm);
        s->bind(36, *summary.p95_abs_error_mm);
      }
      s->bind(37, summary.covered_length_mm);
      internal::BindBlob(*s, 38, packed);
      internal::BindBlob(*s, 39, packed_speeds);
      internal::BindBlob(*s, 40, packed_sequences);
      s->exec();
    }
    internal::InsertCalibrationLinks(
        connection, "INSERT INTO run_calibrations (run_id, calibration_id) VALUES (?, ?)",
        stored.id, name, "calibration_ids", stored.calibration_ids);
    transaction.Commit();
    return stored;
  });
}

Run RunRepository::Get(const std::string& id) {
  ValidateResourceId("id", id);
  const std::string name = ResourceName(id);
  auto& connection = ConnectionOf(db_);
  return Translated(fmt::format("getting {}", name), [&] {
    StatementUse s = connection.Use(fmt::format("SELECT {} FROM runs WHERE id = ?", kColumns));
    s->bindNoCopy(1, id);
    if (!s->executeStep()) {
      throw NotFoundError(name);
    }
    return ReadRun(connection, *s);
  });
}

Page<Run> RunRepository::List(const PageRequest& request, const std::optional<std::string>& path_id,
                              const std::optional<std::string>& localisation_id) {
  if (path_id.has_value()) {
    ValidateResourceId("path_id", *path_id);
  }
  if (localisation_id.has_value()) {
    ValidateResourceId("localisation_id", *localisation_id);
  }
  auto& connection = ConnectionOf(db_);
  return Translated("listing runs", [&] {
    std::string filter;
    std::vector<std::string> extra;
    std::vector<std::string> scope_terms;
    if (path_id.has_value()) {
      filter += " AND path_id = ?";
      extra.push_back(*path_id);
      scope_terms.push_back(fmt::format("path_id={}", *path_id));
    }
    if (localisation_id.has_value()) {
      filter += " AND localisation_id = ?";
      extra.push_back(*localisation_id);
      scope_terms.push_back(fmt::format("localisation_id={}", *localisation_id));
    }
    const std::string sql = fmt::format(
        "SELECT {} FROM runs WHERE (create_time_us, id) > (?, ?){} "
        "ORDER BY create_time_us, id LIMIT ?",
        kColumns, filter);
    const std::string scope =
        scope_terms.empty() ? "runs" : fmt::format("runs?{}", fmt::join(scope_terms, "&"));
    return internal::RunListQuery<Run>(
        connection, sql, scope, request, extra,
        [&](const SQLite::Statement& s) { return ReadRun(connection, s); },
        [](const Run& r) { return std::pair(r.create_time_us, r.id); });
  });
}

std::vector<TrackingErrorSample> RunRepository::LoadTrackingError(const std::string& id) {
  ValidateResourceId("id", id);
  const std::string name = ResourceName(id);
  auto& connection = ConnectionOf(db_);
  return Translated(fmt::format("loading the tracking error of {}", name), [&] {
    StatementUse s = connection.Use(
        "SELECT sample_count, tracking_error, tracking_speeds, tracking_sequences FROM runs "
        "WHERE id = ?");
    s->bindNoCopy(1, id);
    if (!s->executeStep()) {
      throw NotFoundError(name);
    }
    const auto count = static_cast<std::size_t>(s->getColumn(0).getInt64());
    const std::uint8_t* errors =
        SeriesBlob(s->getColumn(1), count, kPackedSampleBytes, name, "tracking_error");
    const std::uint8_t* speed_data =
        SeriesBlob(s->getColumn(2), count, kPackedSpeedBytes, name, "tracking_speeds");
    const std::uint8_t* sequence_data =
        SeriesBlob(s->getColumn(3), count, kPackedSequenceBytes, name, "tracking_sequences");
    std::vector<TrackingErrorSample> samples(count);
    if (count == 0) {
      return samples;
    }
    std::vector<double> flat(count * 2);
    std::vector<double> speeds(count);
    std::vector<std::int64_t> sequences(count);
    internal::DecodeDoubles(errors, flat);
    internal::DecodeDoubles(speed_data, speeds);
    internal::DecodeInt64s(sequence_data, sequences);
    for (std::size_t i = 0; i < count; ++i) {
      samples[i] = TrackingErrorSample{flat[2 * i], flat[2 * i + 1], speeds[i], sequences[i]};
    }
    return samples;
  });
}

std::vector<Pose> RunRepository::LoadGivenPoses(const std::string& id) {
  ValidateResourceId("id", id);
  const std::string name = ResourceName(id);
  auto& connection = ConnectionOf(db_);
  return Translated(fmt::format("loading the given poses of {}", name), [&] {
    StatementUse s = connection.Use("SELECT given_poses FROM runs WHERE id = ?");
    s->bindNoCopy(1, id);
    if (!s->executeStep()) {
      throw NotFoundError(name);
    }
    std::vector<Pose> poses;
    if (s->isColumnNull(0)) {
      return poses;  // A stored path: its poses are the path's.
    }
    const SQLite::Column data = s->getColumn(0);
    const auto bytes = static_cast<std::size_t>(data.getBytes());
    if (bytes % kPackedPoseBytes != 0) {
      throw DatabaseError(SQLITE_CORRUPT,
                          fmt::format("{}: given_poses holds {} bytes, not a whole number of "
                                      "{}-byte poses",
                                      name, bytes, kPackedPoseBytes));
    }
    poses.resize(bytes / kPackedPoseBytes);
    if (!poses.empty()) {
      internal::DecodePoses(static_cast<const std::uint8_t*>(data.getBlob()), poses);
    }
    return poses;
  });
}

void RunRepository::Delete(const std::string& id) {
  ValidateResourceId("id", id);
  const std::string name = ResourceName(id);
  auto& connection = ConnectionOf(db_);
  Translated(fmt::format("deleting {}", name), [&] {
    if (internal::ExecuteWithId(connection, "DELETE FROM runs WHERE id = ?", id) == 0) {
      throw NotFoundError(name);
    }
  });
}

}  // namespace cellsrv::storage
