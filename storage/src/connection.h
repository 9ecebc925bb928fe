#pragma once

// Internal: the SQLite connection behind a Database, its statement cache and the helpers every
// repository uses. Not installed; SQLiteCpp types stay inside the library.

#include <SQLiteCpp/Database.h>
#include <SQLiteCpp/Exception.h>
#include <SQLiteCpp/Statement.h>

#include <cstdint>
#include <memory>
#include <string>
#include <string_view>
#include <unordered_map>
#include <utility>
#include <vector>

#include <fmt/format.h>

#include "cellsrv/storage/database.h"
#include "cellsrv/storage/errors.h"

namespace cellsrv::storage::internal {

/// A cached prepared statement in use: resets it and clears its bindings on scope exit, so a
/// statement abandoned by an exception never keeps a read transaction open.
class StatementUse {
 public:
  explicit StatementUse(SQLite::Statement& statement) : statement_(statement) {}
  ~StatementUse();
  StatementUse(const StatementUse&) = delete;
  StatementUse& operator=(const StatementUse&) = delete;

  SQLite::Statement& operator*() const { return statement_; }
  SQLite::Statement* operator->() const { return &statement_; }

 private:
  SQLite::Statement& statement_;
};

class Connection {
 public:
  Connection(std::string path, SQLite::Database db);

  const std::string& path() const { return path_; }
  SQLite::Database& db() { return db_; }
  sqlite3* handle() const { return db_.getHandle(); }

  /// The prepared statement for `sql`, prepared on first use and kept for the connection's life.
  StatementUse Use(const std::string& sql);

  /// A number unique on this connection, for savepoint names.
  int NextSavepointId() { return ++savepoint_counter_; }

  std::vector<int>& applied_migrations() { return applied_migrations_; }

 private:
  std::string path_;
  SQLite::Database db_;
  // Declared after db_ so the statements are finalized before the connection closes.
  std::unordered_map<std::string, std::unique_ptr<SQLite::Statement>> statements_;
  int savepoint_counter_ = 0;
  std::vector<int> applied_migrations_;
};

struct DatabaseAccess {
  static Connection& Get(Database& db) { return *db.impl_; }
};

inline Connection& ConnectionOf(Database& db) { return DatabaseAccess::Get(db); }

/// Runs `body`, turning SQLiteCpp's exceptions into DatabaseError prefixed with `context`. The
/// library's own StorageErrors pass through unchanged.
template <typename Body>
decltype(auto) Translated(std::string_view context, Body&& body) {
  try {
    return std::forward<Body>(body)();
  } catch (const SQLite::Exception& e) {
    throw DatabaseError(e.getExtendedErrorCode(), fmt::format("{}: {}", context, e.what()));
  }
}

}  // namespace cellsrv::storage::internal
