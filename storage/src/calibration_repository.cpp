#include "cellsrv/storage/calibration_repository.h"

#include <cmath>
#include <map>

#include <fmt/format.h>
#include <sqlite3.h>

#include "cellsrv/storage/errors.h"
#include "pose_codec.h"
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
    "c.produced_by, c.create_time_us, a.calibration_id IS NOT NULL, c.inputs, "
    "c.covariance_labels, c.covariance";
constexpr const char* kFrom =
    " FROM calibrations AS c LEFT JOIN active_calibrations AS a ON a.calibration_id = c.id";

// The schema stores the labels comma-separated, which is why a label must not hold a comma.
constexpr char kLabelSeparator = ',';

std::string JoinLabels(const std::vector<std::string>& labels) {
  std::string joined;
  for (std::size_t i = 0; i < labels.size(); ++i) {
    if (i > 0) {
      joined += kLabelSeparator;
    }
    joined += labels[i];
  }
  return joined;
}

std::vector<std::string> SplitLabels(const std::string& joined) {
  std::vector<std::string> labels;
  if (joined.empty()) {
    return labels;
  }
  std::size_t begin = 0;
  for (;;) {
    const std::size_t end = joined.find(kLabelSeparator, begin);
    labels.push_back(joined.substr(begin, end - begin));
    if (end == std::string::npos) {
      return labels;
    }
    begin = end + 1;
  }
}

// Reads the report's child rows and the covariance (columns 18-20 of kColumns).
void ReadReport(internal::Connection& connection, const SQLite::Statement& s, Calibration& c) {
  CalibrationReport& report = c.report;
  report.inputs = s.getColumn(18).getString();
  report.covariance_labels = SplitLabels(s.getColumn(19).getString());
  const std::size_t n = report.covariance_labels.size();
  const SQLite::Column covariance = s.getColumn(20);
  // The schema's CHECK holds this; a file edited with CHECKs ignored must not make us read past
  // the blob.
  if (static_cast<std::size_t>(covariance.getBytes()) != n * n * sizeof(double)) {
    throw DatabaseError(SQLITE_CORRUPT, fmt::format("{}: covariance holds {} bytes for {} labels",
                                                    CalibrationRepository::ResourceName(c.id),
                                                    covariance.getBytes(), n));
  }
  report.covariance.resize(n * n);
  if (n > 0) {
    internal::DecodeDoubles(static_cast<const std::uint8_t*>(covariance.getBlob()),
                            report.covariance);
  }
  {
    StatementUse f = connection.Use(
        "SELECT name, value FROM calibration_figures WHERE calibration_id = ? ORDER BY position");
    f->bindNoCopy(1, c.id);
    while (f->executeStep()) {
      report.figures.push_back({f->getColumn(0).getString(), f->getColumn(1).getDouble()});
    }
  }
  StatementUse p = connection.Use(
      "SELECT stage, x_mm, y_mm, z_mm, qw, qx, qy, qz, residual_mm FROM calibration_poses "
      "WHERE calibration_id = ? ORDER BY pose_index");
  p->bindNoCopy(1, c.id);
  while (p->executeStep()) {
    report.poses.push_back(
        {p->getColumn(0).getString(), internal::ReadPose(*p, 1), p->getColumn(8).getDouble()});
  }
}

Calibration ReadCalibration(internal::Connection& connection, const SQLite::Statement& s) {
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
  ReadReport(connection, s, c);
  return c;
}

bool IsSnakeCase(std::string_view name) {
  if (name.empty() || name.front() < 'a' || name.front() > 'z') {
    return false;
  }
  for (const char ch : name) {
    if (!((ch >= 'a' && ch <= 'z') || (ch >= '0' && ch <= '9') || ch == '_')) {
      return false;
    }
  }
  return true;
}

void ValidateReport(const CalibrationReport& report) {
  std::map<std::string_view, std::size_t> figure_positions;
  for (std::size_t i = 0; i < report.figures.size(); ++i) {
    const CalibrationFigure& figure = report.figures[i];
    if (!IsSnakeCase(figure.name)) {
      const std::string field = fmt::format("report.figures[{}].name", i);
      throw InvalidArgumentError(
          field, fmt::format("{} \"{}\" is not snake_case ([a-z][a-z0-9_]*, ending in its unit "
                             "where it has one, e.g. rms_residual_mm)",
                             field, figure.name));
    }
    const auto [first, inserted] = figure_positions.emplace(figure.name, i);
    if (!inserted) {
      const std::string field = fmt::format("report.figures[{}].name", i);
      throw InvalidArgumentError(
          field, fmt::format("{} \"{}\" repeats report.figures[{}].name (names are unique)", field,
                             figure.name, first->second));
    }
    if (!std::isfinite(figure.value)) {
      const std::string field = fmt::format("report.figures[{}].value", i);
      throw InvalidArgumentError(
          field, fmt::format("{} ({}) must be finite, got {}", field, figure.name, figure.value));
    }
  }
  for (std::size_t i = 0; i < report.poses.size(); ++i) {
    const CalibrationPose& pose = report.poses[i];
    internal::RequireNonEmpty(fmt::format("report.poses[{}].stage", i), pose.stage);
    internal::ValidatePose(pose.T_base_wrist,
                           [i] { return fmt::format("report.poses[{}].T_base_wrist", i); });
    if (!std::isfinite(pose.residual_mm) || pose.residual_mm < 0.0) {
      const std::string field = fmt::format("report.poses[{}].residual_mm", i);
      throw InvalidArgumentError(
          field, fmt::format("{} must be finite and >= 0, got {}", field, pose.residual_mm));
    }
  }
  const std::vector<std::string>& labels = report.covariance_labels;
  std::map<std::string_view, std::size_t> label_positions;
  for (std::size_t i = 0; i < labels.size(); ++i) {
    const std::string field = fmt::format("report.covariance_labels[{}]", i);
    internal::RequireNonEmpty(field, labels[i]);
    if (labels[i].find(kLabelSeparator) != std::string::npos) {
      throw InvalidArgumentError(
          field, fmt::format("{} \"{}\" must not contain a comma (labels are stored "
                             "comma-separated)",
                             field, labels[i]));
    }
    const auto [first, inserted] = label_positions.emplace(labels[i], i);
    if (!inserted) {
      throw InvalidArgumentError(
          field, fmt::format("{} \"{}\" repeats report.covariance_labels[{}] (labels are unique)",
                             field, labels[i], first->second));
    }
  }
  const std::size_t n = labels.size();
  if (report.covariance.size() != n * n) {
    throw InvalidArgumentError(
        "report.covariance",
        fmt::format("report.covariance has {} values; {} covariance_labels need {} ({}^2, "
                    "row-major)",
                    report.covariance.size(), n, n * n, n));
  }
  for (std::size_t k = 0; k < report.covariance.size(); ++k) {
    if (!std::isfinite(report.covariance[k])) {
      throw InvalidArgumentError(
          "report.covariance",
          fmt::format("report.covariance[{}] (row {}, column {}) must be finite, got {}", k,
                      labels[k / n], labels[k % n], report.covariance[k]));
    }
  }
}

// Inserts the report's child rows; the calibration row must already be there (foreign keys).
void InsertReport(internal::Connection& connection, const Calibration& c) {
  const CalibrationReport& report = c.report;
  for (std::size_t i = 0; i < report.figures.size(); ++i) {
    StatementUse s = connection.Use(
        "INSERT INTO calibration_figures (calibration_id, position, name, value) "
        "VALUES (?, ?, ?, ?)");
    s->bindNoCopy(1, c.id);
    s->bind(2, static_cast<std::int64_t>(i));
    s->bindNoCopy(3, report.figures[i].name);
    s->bind(4, report.figures[i].value);
    s->exec();
  }
  for (std::size_t i = 0; i < report.poses.size(); ++i) {
    const CalibrationPose& pose = report.poses[i];
    StatementUse s = connection.Use(
        "INSERT INTO calibration_poses (calibration_id, pose_index, stage, x_mm, y_mm, z_mm, qw, "
        "qx, qy, qz, residual_mm) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)");
    s->bindNoCopy(1, c.id);
    s->bind(2, static_cast<std::int64_t>(i));
    s->bindNoCopy(3, pose.stage);
    internal::BindPose(*s, 4, pose.T_base_wrist);
    s->bind(11, pose.residual_mm);
    s->exec();
  }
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
  ValidateReport(c.report);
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
  const std::string covariance_labels = JoinLabels(stored.report.covariance_labels);
  Blob covariance(stored.report.covariance.size() * sizeof(double));
  internal::EncodeDoubles(stored.report.covariance, covariance.data());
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
          "create_time_us, inputs, covariance_labels, covariance) "
          "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)");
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
      s->bindNoCopy(18, stored.report.inputs);
      s->bind(19, covariance_labels);
      if (!covariance.empty()) {
        internal::BindBlob(*s, 20, covariance);
      }  // else NULL: no covariance.
      s->exec();
    }
    InsertReport(connection, stored);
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
    return ReadCalibration(connection, *s);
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
    return ReadCalibration(connection, *s);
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
        connection, sql, scope, request, extra,
        [&](const SQLite::Statement& s) { return ReadCalibration(connection, s); },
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
    internal::RequireUnreferenced(
        connection,
        "SELECT localisation_id FROM localisation_calibrations WHERE calibration_id = ? LIMIT 1",
        id, name, "localisations");
    internal::RequireUnreferenced(
        connection, "SELECT id FROM table_backgrounds WHERE calibration_id = ? LIMIT 1", id, name,
        "tableBackgrounds");
    {
      // The report's rows go with it (ON DELETE CASCADE).
      StatementUse del = connection.Use("DELETE FROM calibrations WHERE id = ?");
      del->bindNoCopy(1, id);
      del->exec();
    }
    transaction.Commit();
  });
}

}  // namespace cellsrv::storage
