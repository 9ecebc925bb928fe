#pragma once

// The audit log: who did what to which resource, append-only.

#include <cstdint>
#include <optional>
#include <string>

#include "cellsrv/storage/database.h"
#include "cellsrv/storage/resources.h"

namespace cellsrv::storage {

struct AuditEntry {
  /// Output only: position in the log, increasing, never reused.
  std::int64_t sequence = 0;
  /// [us since the Unix epoch, UTC] 0 on Append means "now".
  std::int64_t time_us = 0;
  /// Who: the authenticated client identity. Required.
  std::string actor;
  /// What: the RPC or procedure, e.g. "CreatePath". Required.
  std::string action;
  /// Which resource, e.g. "paths/seam-1"; may be empty for cell-wide actions.
  std::string resource_name;
  /// Free text or JSON with the particulars.
  std::string details;
};

/// The audit log of a Database. Same threading as the Database, which must outlive it.
class AuditLog {
 public:
  explicit AuditLog(Database& db) : db_(db) {}

  /// Appends an entry and returns it with its sequence (and time, if 0) filled in.
  /// @throws InvalidArgumentError if actor or action is empty.
  AuditEntry Append(const AuditEntry& entry);

  /// Entries in sequence order (oldest first), optionally about one resource only.
  /// @throws InvalidArgumentError for a negative page_size or a bad page_token.
  Page<AuditEntry> List(const PageRequest& request,
                        const std::optional<std::string>& resource_name = {});

 private:
  Database& db_;
};

}  // namespace cellsrv::storage
