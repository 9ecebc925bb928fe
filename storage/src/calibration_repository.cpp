#include "cellsrv/storage/calibration_repository.h"

#include <cmath>

#include <fmt/format.h>

#include "cellsrv/storage/errors.h"
#include "repository_util.h"

namespace cellsrv::storage {
namespace {

using internal::ConnectionOf;
using internal::StatementUse;
using internal::Translated;

// Column order read by ReadCalibration.
constexpr const char* kColumns =
    "c.id, c.kind, c.display_name, c.x_mm, c.y_mm, c.z_mm, c.qw, c.qx, c.qy, c.qz, "
    "c.camera_parameters, c.rms_residual_mm, c.inliers, c.iterations, c.converged, "
    "c.produced_by, c.create_time_us, a.calibration_id IS NOT NULL";
constexpr const char* kFrom =
    " FROM calibrations AS c LEFT JOIN active_calibrations AS a ON a.calibration_id = c.id";

Calibration ReadCalibration(const SQLite::Statement& s) {
  Calibration c;
  c.id = s.getColumn(0).getString();
  c.kind = CalibrationKindFromString("kind", s.getColumn(1).getString());
  c.display_name = s.getColumn(2).getString();
  if (!s.isColumnNull(3)) {
    c.T_wrist_x = internal::ReadPose(s, 3);
  }
  if (!s.isColumnNull(10)) {
    c.camera_parameters = internal::ReadBlob(s, 10);
  }
  c.quality.rms_residual_mm = s.getColumn(11).getDouble();
  c.quality.inliers = s.getColumn(12).getInt64();
  c.quality.iterations = s.getColumn(13).getInt64();
  c.quality.converged = s.getColumn(14).getInt() != 0;
  c.produced_by = s.getColumn(15).getString();
  c.create_time_us = s.getColumn(16).getInt64();
  c.active = s.getColumn(17).getInt() != 0;
  return c;
}

void Validate(const Calibration& c) {
  ValidateResourceId("id", c.id);
  internal::RequireNonEmpty("produced_by", c.produced_by);
  const bool is_camera = c.kind == CalibrationKind::kOverheadCamera;
  if (is_camera) {
    if (c.T_wrist_x.has_value()) {
      throw InvalidArgumentError("T_wrist_x",
                                 "T_wrist_x must be absent for an overhead_camera calibration");
    }
    if (c.camera_parameters.empty()) {
      throw InvalidArgumentError("camera_parameters",
                                 "camera_parameters must not be empty for an overhead_camera "
                                 "calibration");
    }
  } else {
    if (!c.T_wrist_x.has_value()) {
      throw InvalidArgumentError(
          "T_wrist_x", fmt::format("T_wrist_x is required for a {} calibration", ToString(c.kind)));
    }
    internal::ValidatePose("T_wrist_x", *c.T_wrist_x);
    if (!c.camera_parameters.empty()) {
      throw InvalidArgumentError(
          "camera_parameters",
          fmt::format("camera_parameters must be empty for a {} calibration ({} bytes given)",
                      ToString(c.kind), c.camera_parameters.size()));
    }
  }
  const FitQuality& q = c.quality;
  if (!std::isfinite(q.rms_residual_mm) || q.rms_residual_mm < 0.0) {
    throw InvalidArgumentError(
        "quality.rms_residual_mm",
        fmt::format("quality.rms_residual_mm must be finite and >= 0, got {}", q.rms_residual_mm));
  }
  if (q.inliers < 0) {
    throw InvalidArgumentError("quality.inliers",
                               fmt::format("quality.inliers must be >= 0, got {}", q.inliers));
  }
  if (q.iterations < 0) {
    throw InvalidArgumentError(
        "quality.iterations", fmt::format("quality.iterations must be >= 0, got {}", q.iterations));
  }
}

void SetActive(internal::Connection& connection, CalibrationKind kind, const std::string& id,
               bool replace) {
  StatementUse statement = connection.Use(
      replace ? "INSERT INTO active_calibrations (kind, calibration_id) VALUES (?, ?) "
                "ON CONFLICT (kind) DO UPDATE SET calibration_id = excluded.calibration_id"
              : "INSERT INTO active_calibrations (kind, calibration_id) VALUES (?, ?) "
                "ON CONFLICT (kind) DO NOTHING");
  internal::BindText(*statement, 1, ToString(kind));
  statement->bindNoCopy(2, id);
  statement->exec();
}

}  // namespace

std::string_view ToString(CalibrationKind kind) {
  switch (kind) {
    case CalibrationKind::kLaser:
      return "laser";
    case CalibrationKind::kTool:
      return "tool";
    case CalibrationKind::kOverheadCamera:
      return "overhead_camera";
  }
  throw std::logic_error("unknown CalibrationKind");
}

CalibrationKind CalibrationKindFromString(std::string_view field, std::string_view text) {
  for (CalibrationKind kind :
       {CalibrationKind::kLaser, CalibrationKind::kTool, CalibrationKind::kOverheadCamera}) {
    if (ToString(kind) == text) {
      return kind;
    }
  }
  throw InvalidArgumentError(
      std::string(field),
      fmt::format("{} \"{}\" is not a calibration kind (laser, tool, overhead_camera)", field,
                  text));
}

std::string CalibrationRepository::ResourceName(std::string_view id) {
  return fmt::format("calibrations/{}", id);
}

Calibration CalibrationRepository::Create(const Calibration& calibration, Activation activation) {
  Validate(calibration);
  const std::string name = ResourceName(calibration.id);
  Calibration stored = calibration;
  stored.create_time_us = internal::TimeOrNow(calibration.create_time_us);
  auto& connection = ConnectionOf(db_);
  return Translated(fmt::format("creating {}", name), [&] {
    Transaction transaction(db_);
    if (internal::Exists(connection, "SELECT 1 FROM calibrations WHERE id = ?", stored.id)) {
      throw AlreadyExistsError(name);
    }
    {
      StatementUse s = connection.Use(
          "INSERT INTO calibrations (id, kind, display_name, x_mm, y_mm, z_mm, qw, qx, qy, qz, "
          "camera_parameters, rms_residual_mm, inliers, iterations, converged, produced_by, "
          "create_time_us) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)");
      s->bindNoCopy(1, stored.id);
      internal::BindText(*s, 2, ToString(stored.kind));
      s->bindNoCopy(3, stored.display_name);
      if (stored.T_wrist_x.has_value()) {
        internal::BindPose(*s, 4, *stored.T_wrist_x);
      }  // else the pose columns stay NULL (cleared bindings).
      if (!stored.camera_parameters.empty()) {
        internal::BindBlob(*s, 11, stored.camera_parameters);
      }
      s->bind(12, stored.quality.rms_residual_mm);
      s->bind(13, stored.quality.inliers);
      s->bind(14, stored.quality.iterations);
      s->bind(15, stored.quality.converged ? 1 : 0);
      s->bindNoCopy(16, stored.produced_by);
      s->bind(17, stored.create_time_us);
      s->exec();
    }
    // A kind's first calibration becomes active either way: exactly one is active per kind.
    SetActive(connection, stored.kind, stored.id, activation == Activation::kActivate);
    {
      StatementUse active =
          connection.Use("SELECT calibration_id = ? FROM active_calibrations WHERE kind = ?");
      active->bindNoCopy(1, stored.id);
      internal::BindText(*active, 2, ToString(stored.kind));
      stored.active = active->executeStep() && active->getColumn(0).getInt() != 0;
    }
    transaction.Commit();
    return stored;
  });
}

Calibration CalibrationRepository::Get(const std::string& id) {
  ValidateResourceId("id", id);
  const std::string name = ResourceName(id);
  auto& connection = ConnectionOf(db_);
  return Translated(fmt::format("getting {}", name), [&] {
    StatementUse s = connection.Use(fmt::format("SELECT {}{} WHERE c.id = ?", kColumns, kFrom));
    s->bindNoCopy(1, id);
    if (!s->executeStep()) {
      throw NotFoundError(name);
    }
    return ReadCalibration(*s);
  });
}

Calibration CalibrationRepository::GetActive(CalibrationKind kind) {
  auto& connection = ConnectionOf(db_);
  return Translated(fmt::format("getting the active {} calibration", ToString(kind)), [&] {
    StatementUse s = connection.Use(fmt::format(
        "SELECT {} FROM active_calibrations AS a JOIN calibrations AS c ON c.id = a.calibration_id "
        "WHERE a.kind = ?",
        kColumns));
    internal::BindText(*s, 1, ToString(kind));
    if (!s->executeStep()) {
      throw NotFoundError(
          "calibrations",
          fmt::format("no {} calibration is active: none has been created", ToString(kind)));
    }
    return ReadCalibration(*s);
  });
}

void CalibrationRepository::Activate(const std::string& id) {
  ValidateResourceId("id", id);
  const std::string name = ResourceName(id);
  auto& connection = ConnectionOf(db_);
  Translated(fmt::format("activating {}", name), [&] {
    Transaction transaction(db_);
    std::string kind;
    {
      StatementUse s = connection.Use("SELECT kind FROM calibrations WHERE id = ?");
      s->bindNoCopy(1, id);
      if (!s->executeStep()) {
        throw NotFoundError(name);
      }
      kind = s->getColumn(0).getString();
    }
    SetActive(connection, CalibrationKindFromString("kind", kind), id, /*replace=*/true);
    transaction.Commit();
  });
}

Page<Calibration> CalibrationRepository::List(const PageRequest& request,
                                              std::optional<CalibrationKind> kind) {
  auto& connection = ConnectionOf(db_);
  return Translated("listing calibrations", [&] {
    const std::string where = kind.has_value() ? " AND c.kind = ?" : "";
    const std::string sql = fmt::format(
        "SELECT {}{} WHERE (c.create_time_us, c.id) > (?, ?){} "
        "ORDER BY c.create_time_us, c.id LIMIT ?",
        kColumns, kFrom, where);
    std::vector<std::string> extra;
    if (kind.has_value()) {
      extra.emplace_back(ToString(*kind));
    }
    const std::string scope =
        kind.has_value() ? fmt::format("calibrations?kind={}", ToString(*kind)) : "calibrations";
    return internal::RunListQuery<Calibration>(
        connection, sql, scope, request, extra, ReadCalibration,
        [](const Calibration& c) { return std::pair(c.create_time_us, c.id); });
  });
}

void CalibrationRepository::Delete(const std::string& id) {
  ValidateResourceId("id", id);
  const std::string name = ResourceName(id);
  auto& connection = ConnectionOf(db_);
  Translated(fmt::format("deleting {}", name), [&] {
    Transaction transaction(db_);
    {
      StatementUse s = connection.Use(
          "SELECT c.kind, a.calibration_id IS NOT NULL FROM calibrations AS c "
          "LEFT JOIN active_calibrations AS a ON a.calibration_id = c.id WHERE c.id = ?");
      s->bindNoCopy(1, id);
      if (!s->executeStep()) {
        throw NotFoundError(name);
      }
      if (s->getColumn(1).getInt() != 0) {
        throw FailedPreconditionError(
            name, fmt::format("cannot delete {}: it is the active {} calibration; activate "
                              "another one first",
                              name, s->getColumn(0).getString()));
      }
    }
    internal::RequireUnreferenced(
        connection, "SELECT path_id FROM path_calibrations WHERE calibration_id = ? LIMIT 1", id,
        name, "paths");
    internal::RequireUnreferenced(
        connection, "SELECT run_id FROM run_calibrations WHERE calibration_id = ? LIMIT 1", id,
        name, "runs");
    internal::RequireUnreferenced(connection,
                                  "SELECT reference_part_id FROM reference_part_calibrations "
                                  "WHERE calibration_id = ? LIMIT 1",
                                  id, name, "referenceParts");
    {
      StatementUse del = connection.Use("DELETE FROM calibrations WHERE id = ?");
      del->bindNoCopy(1, id);
      del->exec();
    }
    transaction.Commit();
  });
}

}  // namespace cellsrv::storage
