#include "cellsrv/storage/table_background_repository.h"

#include <fmt/format.h>

#include "cellsrv/storage/calibration_repository.h"
#include "cellsrv/storage/errors.h"
#include "repository_util.h"

namespace cellsrv::storage {
namespace {

using internal::ConnectionOf;
using internal::StatementUse;
using internal::Translated;

constexpr const char* kColumns = "id, image_png, calibration_id, produced_by, create_time_us";

TableBackground ReadBackground(const SQLite::Statement& s) {
  TableBackground b;
  b.id = s.getColumn(0).getString();
  b.image_png = internal::ReadBlob(s, 1);
  b.calibration_id = s.getColumn(2).getString();
  b.produced_by = s.getColumn(3).getString();
  b.create_time_us = s.getColumn(4).getInt64();
  return b;
}

}  // namespace

std::string TableBackgroundRepository::ResourceName(std::string_view id) {
  return fmt::format("tableBackgrounds/{}", id);
}

TableBackground TableBackgroundRepository::Create(const TableBackground& background) {
  ValidateResourceId("id", background.id);
  ValidateResourceId("calibration_id", background.calibration_id);
  internal::RequirePng("image_png", background.image_png, false);
  internal::RequireNonEmpty("produced_by", background.produced_by);
  TableBackground stored = background;
  stored.create_time_us = internal::TimeOrNow(background.create_time_us);
  const std::string name = ResourceName(stored.id);
  auto& connection = ConnectionOf(db_);
  return Translated(fmt::format("creating {}", name), [&] {
    Transaction transaction(db_);
    if (internal::Exists(connection, "SELECT 1 FROM table_backgrounds WHERE id = ?", stored.id)) {
      throw AlreadyExistsError(name);
    }
    internal::RequireReferenced(
        connection, "SELECT 1 FROM calibrations WHERE id = ?", stored.calibration_id,
        CalibrationRepository::ResourceName(stored.calibration_id), "calibration_id", name);
    StatementUse s = connection.Use(
        "INSERT INTO table_backgrounds (id, image_png, calibration_id, produced_by, "
        "create_time_us) VALUES (?, ?, ?, ?, ?)");
    s->bindNoCopy(1, stored.id);
    internal::BindBlob(*s, 2, stored.image_png);
    s->bindNoCopy(3, stored.calibration_id);
    s->bindNoCopy(4, stored.produced_by);
    s->bind(5, stored.create_time_us);
    s->exec();
    transaction.Commit();
    return stored;
  });
}

TableBackground TableBackgroundRepository::Get(const std::string& id) {
  ValidateResourceId("id", id);
  const std::string name = ResourceName(id);
  auto& connection = ConnectionOf(db_);
  return Translated(fmt::format("getting {}", name), [&] {
    StatementUse s =
        connection.Use(fmt::format("SELECT {} FROM table_backgrounds WHERE id = ?", kColumns));
    s->bindNoCopy(1, id);
    if (!s->executeStep()) {
      throw NotFoundError(name);
    }
    return ReadBackground(*s);
  });
}

std::optional<TableBackground> TableBackgroundRepository::Newest() {
  auto& connection = ConnectionOf(db_);
  return Translated("getting the newest table background", [&] {
    StatementUse s = connection.Use(fmt::format(
        "SELECT {} FROM table_backgrounds ORDER BY create_time_us DESC, id DESC LIMIT 1",
        kColumns));
    std::optional<TableBackground> newest;
    if (s->executeStep()) {
      newest = ReadBackground(*s);
    }
    return newest;
  });
}

void TableBackgroundRepository::Delete(const std::string& id) {
  ValidateResourceId("id", id);
  const std::string name = ResourceName(id);
  auto& connection = ConnectionOf(db_);
  Translated(fmt::format("deleting {}", name), [&] {
    Transaction transaction(db_);
    if (internal::ExecuteWithId(connection, "DELETE FROM table_backgrounds WHERE id = ?", id) ==
        0) {
      throw NotFoundError(name);
    }
    transaction.Commit();
  });
}

}  // namespace cellsrv::storage
