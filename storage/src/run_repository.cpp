#include "cellsrv/storage/run_repository.h"

#include <algorithm>
#include <cmath>

#include <fmt/format.h>
#include <sqlite3.h>

#include "cellsrv/storage/errors.h"
#include "cellsrv/storage/path_repository.h"
#include "pose_codec.h"
#include "repository_util.h"

namespace cellsrv::storage {
namespace {

using internal::ConnectionOf;
using internal::kPackedSampleBytes;
using internal::StatementUse;
using internal::Translated;

constexpr const char* kColumns =
    "id, path_id, part_x_mm, part_y_mm, part_z_mm, part_qw, part_qx, part_qy, part_qz, status, "
    "status_message, produced_by, create_time_us, sample_count, mean_abs_error_mm, "
    "rms_error_mm, max_abs_error_mm";
constexpr const char* kCalibrationIdsSql =
    "SELECT calibration_id FROM run_calibrations WHERE run_id = ? ORDER BY calibration_id";

std::optional<double> OptionalDouble(const SQLite::Statement& s, int column) {
  if (s.isColumnNull(column)) {
    return std::nullopt;
  }
  return s.getColumn(column).getDouble();
}

Run ReadRun(internal::Connection& connection, const SQLite::Statement& s) {
  Run r;
  r.id = s.getColumn(0).getString();
  r.path_id = s.getColumn(1).getString();
  r.T_base_part = internal::ReadPose(s, 2);
  r.status = RunStatusFromString("status", s.getColumn(9).getString());
  r.status_message = s.getColumn(10).getString();
  r.produced_by = s.getColumn(11).getString();
  r.create_time_us = s.getColumn(12).getInt64();
  r.tracking_error.sample_count = s.getColumn(13).getInt64();
  r.tracking_error.mean_abs_error_mm = OptionalDouble(s, 14);
  r.tracking_error.rms_error_mm = OptionalDouble(s, 15);
  r.tracking_error.max_abs_error_mm = OptionalDouble(s, 16);
  r.calibration_ids = internal::ReadIds(connection, kCalibrationIdsSql, r.id);
  return r;
}

TrackingErrorSummary ValidateAndSummarise(std::span<const TrackingErrorSample> samples) {
  TrackingErrorSummary summary;
  summary.sample_count = static_cast<std::int64_t>(samples.size());
  if (samples.empty()) {
    return summary;
  }
  double sum_abs = 0.0;
  double sum_squares = 0.0;
  double max_abs = 0.0;
  for (std::size_t i = 0; i < samples.size(); ++i) {
    const TrackingErrorSample& sample = samples[i];
    if (!std::isfinite(sample.s_mm) || !std::isfinite(sample.error_mm)) {
      const std::string field = fmt::format("samples[{}]", i);
      throw InvalidArgumentError(field, fmt::format("{} must be finite, got s_mm {}, error_mm {}",
                                                    field, sample.s_mm, sample.error_mm));
    }
    const double magnitude = std::abs(sample.error_mm);
    sum_abs += magnitude;
    sum_squares += magnitude * magnitude;
    max_abs = std::max(max_abs, magnitude);
  }
  const double n = static_cast<double>(samples.size());
  summary.mean_abs_error_mm = sum_abs / n;
  summary.rms_error_mm = std::sqrt(sum_squares / n);
  summary.max_abs_error_mm = max_abs;
  return summary;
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

std::string RunRepository::ResourceName(std::string_view id) { return fmt::format("runs/{}", id); }

Run RunRepository::Create(const Run& run, std::span<const TrackingErrorSample> samples) {
  ValidateResourceId("id", run.id);
  ValidateResourceId("path_id", run.path_id);
  internal::ValidatePose("T_base_part", run.T_base_part);
  internal::ValidateIdList("calibration_ids", run.calibration_ids);
  internal::RequireNonEmpty("produced_by", run.produced_by);
  Run stored = run;
  stored.tracking_error = ValidateAndSummarise(samples);
  stored.create_time_us = internal::TimeOrNow(run.create_time_us);
  std::sort(stored.calibration_ids.begin(), stored.calibration_ids.end());
  const std::string name = ResourceName(stored.id);

  std::vector<double> flat;
  flat.reserve(samples.size() * 2);
  for (const TrackingErrorSample& sample : samples) {
    flat.push_back(sample.s_mm);
    flat.push_back(sample.error_mm);
  }
  std::vector<std::uint8_t> packed(samples.size() * kPackedSampleBytes);
  internal::EncodeDoubles(flat, packed.data());

  auto& connection = ConnectionOf(db_);
  return Translated(fmt::format("creating {}", name), [&] {
    Transaction transaction(db_);
    if (internal::Exists(connection, "SELECT 1 FROM runs WHERE id = ?", stored.id)) {
      throw AlreadyExistsError(name);
    }
    internal::RequireReferenced(connection, "SELECT 1 FROM paths WHERE id = ?", stored.path_id,
                                PathRepository::ResourceName(stored.path_id), "path_id", name);
    {
      StatementUse s = connection.Use(
          "INSERT INTO runs (id, path_id, part_x_mm, part_y_mm, part_z_mm, part_qw, part_qx, "
          "part_qy, part_qz, status, status_message, produced_by, create_time_us, sample_count, "
          "mean_abs_error_mm, rms_error_mm, max_abs_error_mm, tracking_error) "
          "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)");
      s->bindNoCopy(1, stored.id);
      s->bindNoCopy(2, stored.path_id);
      internal::BindPose(*s, 3, stored.T_base_part);
      internal::BindText(*s, 10, ToString(stored.status));
      s->bindNoCopy(11, stored.status_message);
      s->bindNoCopy(12, stored.produced_by);
      s->bind(13, stored.create_time_us);
      const TrackingErrorSummary& summary = stored.tracking_error;
      s->bind(14, summary.sample_count);
      if (summary.sample_count > 0) {
        s->bind(15, *summary.mean_abs_error_mm);
        s->bind(16, *summary.rms_error_mm);
        s->bind(17, *summary.max_abs_error_mm);
      }
      internal::BindBlob(*s, 18, packed);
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

Page<Run> RunRepository::List(const PageRequest& request,
                              const std::optional<std::string>& path_id) {
  if (path_id.has_value()) {
    ValidateResourceId("path_id", *path_id);
  }
  auto& connection = ConnectionOf(db_);
  return Translated("listing runs", [&] {
    const std::string sql = fmt::format(
        "SELECT {} FROM runs WHERE (create_time_us, id) > (?, ?){} "
        "ORDER BY create_time_us, id LIMIT ?",
        kColumns, path_id.has_value() ? " AND path_id = ?" : "");
    std::vector<std::string> extra;
    if (path_id.has_value()) {
      extra.push_back(*path_id);
    }
    const std::string scope =
        path_id.has_value() ? fmt::format("runs?path_id={}", *path_id) : "runs";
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
    StatementUse s = connection.Use("SELECT sample_count, tracking_error FROM runs WHERE id = ?");
    s->bindNoCopy(1, id);
    if (!s->executeStep()) {
      throw NotFoundError(name);
    }
    const auto count = static_cast<std::size_t>(s->getColumn(0).getInt64());
    const SQLite::Column data = s->getColumn(1);
    if (static_cast<std::size_t>(data.getBytes()) != count * kPackedSampleBytes) {
      throw DatabaseError(SQLITE_CORRUPT,
                          fmt::format("{}: tracking_error holds {} bytes for {} samples", name,
                                      data.getBytes(), count));
    }
    std::vector<double> flat(count * 2);
    if (count > 0) {
      internal::DecodeDoubles(static_cast<const std::uint8_t*>(data.getBlob()), flat);
    }
    std::vector<TrackingErrorSample> samples(count);
    for (std::size_t i = 0; i < count; ++i) {
      samples[i] = TrackingErrorSample{flat[2 * i], flat[2 * i + 1]};
    }
    return samples;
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
