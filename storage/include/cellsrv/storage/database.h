#pragma once

// The cell's SQLite database: one file per cell, opened once, migrated on open.
//
// Durability: the connection runs in WAL mode with synchronous=FULL, so when a write
// transaction's Commit() returns (or a repository's Create/Delete returns) the change has been
// fsync'ed to the write-ahead log and survives a process crash or power loss. A crash at any
// other moment leaves the file as of the last commit (WAL recovery on the next Open).
//
// Threading: a Database, the Transactions on it and the repositories built on it must be used
// from one thread at a time; none of them locks. The server owns one Database and serialises
// every call on it with its own mutex. Work that should not hold that mutex for long (a backup)
// opens a second Database on the same file: WAL lets one connection read while another writes.
// Never carry a Database across fork(); open one in the child.

#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <span>
#include <string>
#include <variant>
#include <vector>

namespace cellsrv::storage {

namespace internal {
class Connection;
struct DatabaseAccess;
}  // namespace internal

/// Bytes stored as an SQLite BLOB.
using Blob = std::vector<std::uint8_t>;

/// One SQL value as Database::Query returns it (and as it takes parameters): NULL, INTEGER,
/// REAL, TEXT or BLOB.
using SqlValue = std::variant<std::monostate, std::int64_t, double, std::string, Blob>;

/// The result of Database::Query.
struct QueryResult {
  std::vector<std::string> columns;
  std::vector<std::vector<SqlValue>> rows;
};

/// Options of Database::Open, with their defaults.
struct DatabaseOptions {
  /// How long a statement waits for another connection's lock before failing with
  /// DatabaseError (busy() true).
  std::chrono::milliseconds busy_timeout{5000};
  /// Create the file if it does not exist. If false, opening a missing file throws
  /// DatabaseError.
  bool create_if_missing = true;
};

/// Progress of Database::Backup: called after each step with the pages copied so far and the
/// source's current page count. Return false to cancel.
using BackupProgress = std::function<bool(std::int64_t copied_pages, std::int64_t total_pages)>;

/// An open, migrated cell database. See the file comment for durability and threading.
class Database {
 public:
  /// Opens (creating unless options say otherwise) the database at `path`, or a private
  /// in-memory database for ":memory:". Sets foreign_keys=ON, the busy timeout,
  /// synchronous=FULL and, for files, journal_mode=WAL; registers the pose SQL functions (see
  /// path_repository.h); then applies every migration the file lacks, each in its own
  /// transaction together with its `PRAGMA user_version`.
  /// @throws SchemaVersionError if the file's user_version is newer than this code knows.
  /// @throws DatabaseError if SQLite cannot open the file, it is not a database, WAL cannot be
  ///   enabled, or a migration fails (the file then stays at the last migration that committed).
  static std::unique_ptr<Database> Open(const std::string& path,
                                        const DatabaseOptions& options = {});

  ~Database();
  Database(const Database&) = delete;
  Database& operator=(const Database&) = delete;

  /// The path given to Open.
  const std::string& path() const;

  /// The file's schema version (PRAGMA user_version): the number of the last migration applied.
  int schema_version() const;

  /// The newest schema version this code knows; Open brings every file up to it.
  static int supported_schema_version();

  /// The migration versions this Open applied, in order; empty when the file was up to date.
  const std::vector<int>& applied_migrations() const;

  /// Runs PRAGMA integrity_check and returns its rows joined by '\n': "ok" for a sound file.
  std::string IntegrityCheck();

  /// Copies the whole database into a new file at `dest_path` while it stays in use (SQLite's
  /// online backup), `pages_per_step` pages per step, calling `progress` after every step.
  /// The copy is a consistent snapshot and durable when this returns. When another connection
  /// writes to the source between steps SQLite restarts the copy; writes through this same
  /// Database are carried into the copy instead. Blocks the calling thread until done.
  /// @returns the number of pages in the copy.
  /// @throws InvalidArgumentError ("pages_per_step") if pages_per_step < 1.
  /// @throws AlreadyExistsError if dest_path exists (a backup never overwrites a file).
  /// @throws CancelledError if `progress` returned false; the partial copy is removed.
  /// @throws DatabaseError on SQLite failure; the partial copy is removed.
  std::int64_t Backup(const std::string& dest_path, int pages_per_step,
                      const BackupProgress& progress = {});

  /// Runs one or more SQL statements that return no rows (maintenance, tests). Bypasses every
  /// repository check except the schema's own constraints (foreign keys are enforced).
  /// @throws DatabaseError on any SQLite error.
  void Execute(const std::string& sql);

  /// Runs one read-only SQL statement with positional parameters (?1, ?2, ...) and returns all
  /// of its rows. This is the door for ad-hoc queries, e.g. over the `path_poses` view.
  /// @throws InvalidArgumentError ("sql") if the text is not exactly one read-only statement.
  /// @throws DatabaseError on any other SQLite error.
  QueryResult Query(const std::string& sql, std::span<const SqlValue> parameters = {});

 private:
  friend struct internal::DatabaseAccess;
  explicit Database(std::unique_ptr<internal::Connection> impl);
  std::unique_ptr<internal::Connection> impl_;
};

/// A write transaction: BEGIN IMMEDIATE on construction (so a writer never fails half-way with
/// a lock upgrade), rolled back by the destructor unless Commit() was called. Inside another
/// open Transaction on the same Database it becomes a SAVEPOINT, so repository calls compose:
/// an outer Transaction makes several Creates atomic. Used from the Database's thread only.
class Transaction {
 public:
  /// @throws DatabaseError if the transaction cannot start (e.g. busy past the timeout).
  explicit Transaction(Database& db);
  /// Rolls back unless committed; never throws (a failed rollback is logged).
  ~Transaction();
  Transaction(const Transaction&) = delete;
  Transaction& operator=(const Transaction&) = delete;

  /// Commits (or releases the savepoint). For an outermost transaction the data is durable when
  /// this returns. @throws DatabaseError on failure (the transaction is then rolled back);
  /// @throws std::logic_error if called twice.
  void Commit();

 private:
  Database& db_;
  std::string savepoint_;  // Empty for an outermost BEGIN ... COMMIT.
  bool committed_ = false;
};

}  // namespace cellsrv::storage
