#include "cellsrv/storage/audit_log.h"

#include <fmt/format.h>

#include "cellsrv/storage/errors.h"
#include "repository_util.h"

namespace cellsrv::storage {
namespace {

using internal::ConnectionOf;
using internal::StatementUse;
using internal::Translated;

constexpr const char* kColumns = "sequence, time_us, actor, action, resource_name, details";

AuditEntry ReadEntry(const SQLite::Statement& s) {
  AuditEntry e;
  e.sequence = s.getColumn(0).getInt64();
  e.time_us = s.getColumn(1).getInt64();
  e.actor = s.getColumn(2).getString();
  e.action = s.getColumn(3).getString();
  e.resource_name = s.getColumn(4).getString();
  e.details = s.getColumn(5).getString();
  return e;
}

}  // namespace

AuditEntry AuditLog::Append(const AuditEntry& entry) {
  internal::RequireNonEmpty("actor", entry.actor);
  internal::RequireNonEmpty("action", entry.action);
  AuditEntry stored = entry;
  stored.time_us = internal::TimeOrNow(entry.time_us);
  auto& connection = ConnectionOf(db_);
  return Translated("appending to the audit log", [&] {
    StatementUse s = connection.Use(
        "INSERT INTO audit_log (time_us, actor, action, resource_name, details) "
        "VALUES (?, ?, ?, ?, ?)");
    s->bind(1, stored.time_us);
    s->bindNoCopy(2, stored.actor);
    s->bindNoCopy(3, stored.action);
    s->bindNoCopy(4, stored.resource_name);
    s->bindNoCopy(5, stored.details);
    s->exec();
    stored.sequence = connection.db().getLastInsertRowid();
    return stored;
  });
}

Page<AuditEntry> AuditLog::List(const PageRequest& request,
                                const std::optional<std::string>& resource_name) {
  auto& connection = ConnectionOf(db_);
  return Translated("listing the audit log", [&] {
    // The cursor is the sequence; its id half is always "" and the query ignores it.
    const std::string sql = fmt::format(
        "SELECT {} FROM audit_log WHERE sequence > ? AND ? = ''{} ORDER BY sequence LIMIT ?",
        kColumns, resource_name.has_value() ? " AND resource_name = ?" : "");
    std::vector<std::string> extra;
    if (resource_name.has_value()) {
      extra.push_back(*resource_name);
    }
    const std::string scope = resource_name.has_value()
                                  ? fmt::format("auditLog?resource_name={}", *resource_name)
                                  : "auditLog";
    return internal::RunListQuery<AuditEntry>(
        connection, sql, scope, request, extra, ReadEntry,
        [](const AuditEntry& e) { return std::pair(e.sequence, std::string()); });
  });
}

}  // namespace cellsrv::storage
