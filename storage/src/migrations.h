#pragma once

// Internal: the numbered schema migrations and the code that applies them.

#include <span>
#include <string>
#include <vector>

namespace SQLite {  // NOLINT(readability-identifier-naming): SQLiteCpp's namespace
class Database;
}  // namespace SQLite

namespace cellsrv::storage::internal {

/// One schema step. Versions are 1, 2, 3, ... in order; a released migration is never edited,
/// a change is a new migration.
struct Migration {
  int version;
  const char* description;
  const char* sql;
};

/// The project's migrations, oldest first.
std::span<const Migration> SchemaMigrations();

/// Brings `db` (whose file is `path`, for messages) up to the last of `migrations`. Each pending
/// migration runs in its own IMMEDIATE transaction together with its `PRAGMA user_version`, so
/// a failure leaves the file at the previous version and a concurrent opener never applies a
/// step twice. @returns the versions applied.
/// @throws SchemaVersionError if the file's user_version is above the last migration.
/// @throws DatabaseError if a migration fails.
std::vector<int> ApplyMigrations(SQLite::Database& db, const std::string& path,
                                 std::span<const Migration> migrations);

}  // namespace cellsrv::storage::internal
