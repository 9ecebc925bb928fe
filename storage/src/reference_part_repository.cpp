#include "cellsrv/storage/reference_part_repository.h"

#include <algorithm>
#include <array>

#include <fmt/format.h>

#include "cellsrv/storage/errors.h"
#include "repository_util.h"

namespace cellsrv::storage {
namespace {

using internal::ConnectionOf;
using internal::StatementUse;
using internal::Translated;

constexpr const char* kColumns =
    "id, display_name, key_areas_json, reference_scans, template_png, produced_by, "
    "create_time_us";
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
  p.calibration_ids = internal::ReadIds(connection, kCalibrationIdsSql, p.id);
  return p;
}

void RequirePngOrEmpty(const Blob& png) {
  static constexpr std::array<std::uint8_t, 8> kSignature = {0x89, 'P',  'N',  'G',
                                                             '\r', '\n', 0x1a, '\n'};
  if (png.empty()) {
    return;
  }
  if (png.size() < kSignature.size() ||
      !std::equal(kSignature.begin(), kSignature.end(), png.begin())) {
    throw InvalidArgumentError(
        "template_png",
        fmt::format("template_png is not a PNG file (no PNG signature in its {} bytes)",
                    png.size()));
  }
}

}  // namespace

std::string ReferencePartRepository::ResourceName(std::string_view id) {
  return fmt::format("referenceParts/{}", id);
}

ReferencePart ReferencePartRepository::Create(const ReferencePart& reference_part) {
  ValidateResourceId("id", reference_part.id);
  internal::RequireNonEmpty("produced_by", reference_part.produced_by);
  internal::ValidateIdList("calibration_ids", reference_part.calibration_ids);
  RequirePngOrEmpty(reference_part.template_png);
  const std::string name = ResourceName(reference_part.id);
  ReferencePart stored = reference_part;
  stored.create_time_us = internal::TimeOrNow(reference_part.create_time_us);
  std::sort(stored.calibration_ids.begin(), stored.calibration_ids.end());
  auto& connection = ConnectionOf(db_);
  return Translated(fmt::format("creating {}", name), [&] {
    internal::RequireValidJson(connection, "key_areas_json", stored.key_areas_json);
    Transaction transaction(db_);
    if (internal::Exists(connection, "SELECT 1 FROM reference_parts WHERE id = ?", stored.id)) {
      throw AlreadyExistsError(name);
    }
    {
      StatementUse s = connection.Use(
          "INSERT INTO reference_parts (id, display_name, key_areas_json, reference_scans, "
          "template_png, produced_by, create_time_us) VALUES (?, ?, ?, ?, ?, ?, ?)");
      s->bindNoCopy(1, stored.id);
      s->bindNoCopy(2, stored.display_name);
      s->bindNoCopy(3, stored.key_areas_json);
      internal::BindBlob(*s, 4, stored.reference_scans);
      internal::BindBlob(*s, 5, stored.template_png);
      s->bindNoCopy(6, stored.produced_by);
      s->bind(7, stored.create_time_us);
      s->exec();
    }
    internal::InsertCalibrationLinks(
        connection,
        "INSERT INTO reference_part_calibrations (reference_part_id, calibration_id) "
        "VALUES (?, ?)",
        stored.id, name, "calibration_ids", stored.calibration_ids);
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
  internal::DeleteUnreferenced(db_, "reference_parts", id, ResourceName(id),
                               "SELECT id FROM paths WHERE reference_part_id = ? LIMIT 1", "paths");
}

}  // namespace cellsrv::storage
