#include "cellsrv/storage/reference_part_repository.h"

#include <algorithm>

#include <fmt/format.h>

#include "cellsrv/storage/errors.h"
#include "cellsrv/storage/path_repository.h"
#include "repository_util.h"

namespace cellsrv::storage {
namespace {

using internal::ConnectionOf;
using internal::StatementUse;
using internal::Translated;

constexpr const char* kColumns =
    "id, display_name, key_areas_json, reference_scans, template_png, produced_by, "
    "create_time_us, x_mm, y_mm, z_mm, qw, qx, qy, qz, silhouette_json";
constexpr const char* kCalibrationIdsSql =
    "SELECT calibration_id FROM reference_part_calibrations WHERE reference_part_id = ? "
    "ORDER BY calibration_id";

ReferencePart ReadReferencePart(internal::Connection& connection, const SQLite::Statement& s) {
  ReferencePart p;
  p.id = s.getColumn(0).getString();
  p.display_name = s.getColumn(1).getString();
  p.key_areas_json = s.getColumn(2).getString();
  p.reference_scans = internal::ReadBlob(s, 3);
  p.template_png = internal::ReadBlob(s, 4);
  p.produced_by = s.getColumn(5).getString();
  p.create_time_us = s.getColumn(6).getInt64();
  p.T_base_part = internal::ReadPose(s, 7);
  p.silhouette_json = s.getColumn(14).getString();
  p.calibration_ids = internal::ReadIds(connection, kCalibrationIdsSql, p.id);
  return p;
}

// Sets the reference part of each path in `path_ids` to `reference_part_id` (whose resource
// name is `name`). Each path must exist and have no reference part yet.
void AttachPaths(internal::Connection& connection, const std::string& reference_part_id,
                 const std::string& name, std::span<const std::string> path_ids) {
  for (std::size_t i = 0; i < path_ids.size(); ++i) {
    const std::string& path_id = path_ids[i];
    const std::string path_name = PathRepository::ResourceName(path_id);
    {
      StatementUse s = connection.Use("SELECT reference_part_id FROM paths WHERE id = ?");
      s->bindNoCopy(1, path_id);
      if (!s->executeStep()) {
        throw NotFoundError(
            path_name, fmt::format("{} not found (attach_path_ids[{}] of {})", path_name, i, name));
      }
      if (!s->isColumnNull(0)) {
        throw FailedPreconditionError(
            path_name,
            fmt::format("cannot attach {} (attach_path_ids[{}]) to {}: it has reference part {} "
                        "already",
                        path_name, i, name,
                        ReferencePartRepository::ResourceName(s->getColumn(0).getString())));
      }
    }
    StatementUse s = connection.Use(
        "UPDATE paths SET reference_part_id = ? WHERE id = ? AND reference_part_id IS NULL");
    s->bindNoCopy(1, reference_part_id);
    s->bindNoCopy(2, path_id);
    s->exec();
  }
}

}  // namespace

std::string ReferencePartRepository::ResourceName(std::string_view id) {
  return fmt::format("referenceParts/{}", id);
}

ReferencePart ReferencePartRepository::Create(const ReferencePart& reference_part,
                                              std::span<const std::string> attach_path_ids) {
  ValidateResourceId("id", reference_part.id);
  internal::RequireNonEmpty("produced_by", reference_part.produced_by);
  internal::ValidateIdList("calibration_ids", reference_part.calibration_ids);
  internal::ValidateIdList("attach_path_ids", attach_path_ids);
  internal::RequirePng("template_png", reference_part.template_png, true);
  internal::ValidatePose("T_base_part", reference_part.T_base_part);
  const std::string name = ResourceName(reference_part.id);
  ReferencePart stored = reference_part;
  stored.create_time_us = internal::TimeOrNow(reference_part.create_time_us);
  std::sort(stored.calibration_ids.begin(), stored.calibration_ids.end());
  auto& connection = ConnectionOf(db_);
  return Translated(fmt::format("creating {}", name), [&] {
    internal::RequireValidJson(connection, "key_areas_json", stored.key_areas_json);
    if (!stored.silhouette_json.empty()) {
      internal::RequireValidJson(connection, "silhouette_json", stored.silhouette_json);
    }
    Transaction transaction(db_);
    if (internal::Exists(connection, "SELECT 1 FROM reference_parts WHERE id = ?", stored.id)) {
      throw AlreadyExistsError(name);
    }
    {
      StatementUse s = connection.Use(
          "INSERT INTO reference_parts (id, display_name, key_areas_json, reference_scans, "
          "template_png, produced_by, create_time_us, x_mm, y_mm, z_mm, qw, qx, qy, qz, "
          "silhouette_json) "
          "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)");
      s->bindNoCopy(1, stored.id);
      s->bindNoCopy(2, stored.display_name);
      s->bindNoCopy(3, stored.key_areas_json);
      internal::BindBlob(*s, 4, stored.reference_scans);
      internal::BindBlob(*s, 5, stored.template_png);
      s->bindNoCopy(6, stored.produced_by);
      s->bind(7, stored.create_time_us);
      internal::BindPose(*s, 8, stored.T_base_part);
      s->bindNoCopy(15, stored.silhouette_json);
      s->exec();
    }
    internal::InsertCalibrationLinks(
        connection,
        "INSERT INTO reference_part_calibrations (reference_part_id, calibration_id) "
        "VALUES (?, ?)",
        stored.id, name, "calibration_ids", stored.calibration_ids);
    AttachPaths(connection, stored.id, name, attach_path_ids);
    transaction.Commit();
    return stored;
  });
}

ReferencePart ReferencePartRepository::Get(const std::string& id) {
  ValidateResourceId("id", id);
  const std::string name = ResourceName(id);
  auto& connection = ConnectionOf(db_);
  return Translated(fmt::format("getting {}", name), [&] {
    StatementUse s =
        connection.Use(fmt::format("SELECT {} FROM reference_parts WHERE id = ?", kColumns));
    s->bindNoCopy(1, id);
    if (!s->executeStep()) {
      throw NotFoundError(name);
    }
    return ReadReferencePart(connection, *s);
  });
}

Page<ReferencePart> ReferencePartRepository::List(const PageRequest& request) {
  auto& connection = ConnectionOf(db_);
  return Translated("listing reference parts", [&] {
    return internal::RunListQuery<ReferencePart>(
        connection,
        fmt::format("SELECT {} FROM reference_parts WHERE (create_time_us, id) > (?, ?) "
                    "ORDER BY create_time_us, id LIMIT ?",
                    kColumns),
        "referenceParts", request, {},
        [&](const SQLite::Statement& s) { return ReadReferencePart(connection, s); },
        [](const ReferencePart& p) { return std::pair(p.create_time_us, p.id); });
  });
}

void ReferencePartRepository::Delete(const std::string& id) {
  ValidateResourceId("id", id);
  const std::string name = ResourceName(id);
  auto& connection = ConnectionOf(db_);
  Translated(fmt::format("deleting {}", name), [&] {
    Transaction transaction(db_);
    if (!internal::Exists(connection, "SELECT 1 FROM reference_parts WHERE id = ?", id)) {
      throw NotFoundError(name);
    }
    internal::RequireUnreferenced(
        connection, "SELECT id FROM paths WHERE reference_part_id = ? LIMIT 1", id, name, "paths");
    internal::RequireUnreferenced(
        connection, "SELECT id FROM localisations WHERE reference_part_id = ? LIMIT 1", id, name,
        "localisations");
    // The calibration links go with it (ON DELETE CASCADE).
    internal::ExecuteWithId(connection, "DELETE FROM reference_parts WHERE id = ?", id);
    transaction.Commit();
  });
}

}  // namespace cellsrv::storage
