#include "cellsrv/storage/database.h"

#include <fcntl.h>
#include <sqlite3.h>
#include <unistd.h>

#include <filesystem>
#include <stdexcept>
#include <system_error>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "connection.h"
#include "migrations.h"
#include "pose_codec.h"

namespace cellsrv::storage {
namespace internal {

StatementUse::~StatementUse() {
  // tryReset() returns the error of the last step, which the caller has already seen as an
  // exception; nothing is left to report here.
  statement_.tryReset();
  try {
    statement_.clearBindings();  // sqlite3_clear_bindings cannot fail; SQLiteCpp still checks.
  } catch (const SQLite::Exception&) {
  }
}

Connection::Connection(std::string path, SQLite::Database db)
    : path_(std::move(path)), db_(std::move(db)) {}

StatementUse Connection::Use(const std::string& sql) {
  auto it = statements_.find(sql);
  if (it == statements_.end()) {
    it = statements_.emplace(sql, std::make_unique<SQLite::Statement>(db_, sql)).first;
  }
  return StatementUse(*it->second);
}

}  // namespace internal

namespace {

using internal::Connection;
using internal::ConnectionOf;
using internal::Translated;

constexpr const char* kMemoryPath = ":memory:";

void CheckSqlite(sqlite3* db, int rc, std::string_view context) {
  if (rc != SQLITE_OK) {
    throw DatabaseError(sqlite3_extended_errcode(db),
                        fmt::format("{}: {}", context, sqlite3_errmsg(db)));
  }
}

// Makes a new file's directory entry durable, so a finished backup survives a power loss.
void SyncParentDirectory(const std::filesystem::path& file) {
  const std::filesystem::path dir =
      file.has_parent_path() ? file.parent_path() : std::filesystem::path(".");
  const int fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd < 0) {
    return;  // Not fatal: the file itself is synced; only the directory entry may lag.
  }
  ::fsync(fd);
  ::close(fd);
}

void RemoveDatabaseFiles(const std::string& path) {
  std::error_code ignored;
  for (const char* suffix : {"", "-journal", "-wal", "-shm"}) {
    std::filesystem::remove(path + suffix, ignored);
  }
}

struct SqliteCloser {
  void operator()(sqlite3* db) const { sqlite3_close_v2(db); }
};

struct StatementFinalizer {
  void operator()(sqlite3_stmt* statement) const { sqlite3_finalize(statement); }
};

SqlValue ColumnValue(sqlite3_stmt* statement, int column) {
  switch (sqlite3_column_type(statement, column)) {
    case SQLITE_INTEGER:
      return static_cast<std::int64_t>(sqlite3_column_int64(statement, column));
    case SQLITE_FLOAT:
      return sqlite3_column_double(statement, column);
    case SQLITE_TEXT:
      return std::string(reinterpret_cast<const char*>(sqlite3_column_text(statement, column)),
                         static_cast<std::size_t>(sqlite3_column_bytes(statement, column)));
    case SQLITE_BLOB: {
      const auto* data = static_cast<const std::uint8_t*>(sqlite3_column_blob(statement, column));
      return Blob(data, data + sqlite3_column_bytes(statement, column));
    }
    default:
      return std::monostate{};
  }
}

int BindValue(sqlite3_stmt* statement, int index, const SqlValue& value) {
  struct Binder {
    sqlite3_stmt* statement;
    int index;
    int operator()(std::monostate) const { return sqlite3_bind_null(statement, index); }
    int operator()(std::int64_t v) const { return sqlite3_bind_int64(statement, index, v); }
    int operator()(double v) const { return sqlite3_bind_double(statement, index, v); }
    int operator()(const std::string& v) const {
      return sqlite3_bind_text64(statement, index, v.data(), v.size(), SQLITE_STATIC, SQLITE_UTF8);
    }
    int operator()(const Blob& v) const {
      return sqlite3_bind_blob64(statement, index, v.data(), v.size(), SQLITE_STATIC);
    }
  };
  return std::visit(Binder{statement, index}, value);
}

}  // namespace

Database::Database(std::unique_ptr<internal::Connection> impl) : impl_(std::move(impl)) {}

Database::~Database() = default;

std::unique_ptr<Database> Database::Open(const std::string& path, const DatabaseOptions& options) {
  return Translated(fmt::format("opening database '{}'", path), [&] {
    // NOMUTEX: the threading contract (one thread at a time) makes SQLite's own lock redundant.
    const int flags = SQLite::OPEN_READWRITE | SQLite::OPEN_NOMUTEX |
                      (options.create_if_missing ? SQLite::OPEN_CREATE : 0);
    SQLite::Database db(path, flags, static_cast<int>(options.busy_timeout.count()));
    CheckSqlite(db.getHandle(), internal::RegisterPackedDataFunctions(db.getHandle()),
                "registering the pose SQL functions");
    db.exec("PRAGMA foreign_keys = ON");
    // Reading the schema here also makes "file is not a database" fail now, not later.
    const std::string journal_mode = db.execAndGet("PRAGMA journal_mode = WAL").getString();
    const bool in_memory = path == kMemoryPath;
    if (journal_mode != "wal" && !(in_memory && journal_mode == "memory")) {
      throw DatabaseError(SQLITE_CANTOPEN,
                          fmt::format("database '{}': cannot enable WAL journal mode (got '{}')",
                                      path, journal_mode));
    }
    // In WAL mode FULL fsyncs the log on every commit: a returned commit is durable.
    db.exec("PRAGMA synchronous = FULL");
    auto connection = std::make_unique<Connection>(path, std::move(db));
    connection->applied_migrations() =
        internal::ApplyMigrations(connection->db(), path, internal::SchemaMigrations());
    return std::unique_ptr<Database>(new Database(std::move(connection)));
  });
}

const std::string& Database::path() const { return impl_->path(); }

int Database::schema_version() const {
  return Translated("reading PRAGMA user_version",
                    [&] { return impl_->db().execAndGet("PRAGMA user_version").getInt(); });
}

int Database::supported_schema_version() {
  return static_cast<int>(internal::SchemaMigrations().size());
}

const std::vector<int>& Database::applied_migrations() const { return impl_->applied_migrations(); }

std::string Database::IntegrityCheck() {
  return Translated("PRAGMA integrity_check", [&] {
    SQLite::Statement statement(impl_->db(), "PRAGMA integrity_check");
    std::string result;
    while (statement.executeStep()) {
      if (!result.empty()) {
        result += '\n';
      }
      result += statement.getColumn(0).getString();
    }
    return result;
  });
}

std::int64_t Database::Backup(const std::string& dest_path, int pages_per_step,
                              const BackupProgress& progress) {
  if (pages_per_step < 1) {
    throw InvalidArgumentError(
        "pages_per_step", fmt::format("pages_per_step must be at least 1, got {}", pages_per_step));
  }
  if (dest_path.empty() || dest_path == kMemoryPath) {
    throw InvalidArgumentError("dest_path",
                               fmt::format("dest_path must name a file, got \"{}\"", dest_path));
  }
  std::error_code ec;
  if (std::filesystem::exists(dest_path, ec)) {
    throw AlreadyExistsError(dest_path);
  }
  sqlite3* raw_dest = nullptr;
  const int open_rc = sqlite3_open_v2(dest_path.c_str(), &raw_dest,
                                      SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE, nullptr);
  std::unique_ptr<sqlite3, SqliteCloser> dest(raw_dest);
  if (open_rc != SQLITE_OK) {
    const std::string message = raw_dest ? sqlite3_errmsg(raw_dest) : sqlite3_errstr(open_rc);
    dest.reset();
    RemoveDatabaseFiles(dest_path);
    throw DatabaseError(open_rc, fmt::format("backup to '{}': {}", dest_path, message));
  }
  sqlite3_backup* backup = sqlite3_backup_init(dest.get(), "main", impl_->handle(), "main");
  if (backup == nullptr) {
    const DatabaseError error(
        sqlite3_extended_errcode(dest.get()),
        fmt::format("backup of '{}' to '{}': {}", path(), dest_path, sqlite3_errmsg(dest.get())));
    dest.reset();
    RemoveDatabaseFiles(dest_path);
    throw error;
  }
  std::int64_t total = 0;
  int rc = SQLITE_OK;
  bool cancelled = false;
  while (true) {
    rc = sqlite3_backup_step(backup, pages_per_step);
    if (rc != SQLITE_OK && rc != SQLITE_DONE && rc != SQLITE_BUSY && rc != SQLITE_LOCKED) {
      break;
    }
    total = sqlite3_backup_pagecount(backup);
    const std::int64_t copied = total - sqlite3_backup_remaining(backup);
    if (progress && !progress(copied, total)) {
      cancelled = true;
      break;
    }
    if (rc == SQLITE_DONE) {
      break;
    }
    if (rc == SQLITE_BUSY || rc == SQLITE_LOCKED) {
      sqlite3_sleep(5);  // Another connection holds a lock for a moment; retry the step.
    }
  }
  const int finish_rc = sqlite3_backup_finish(backup);
  if (cancelled || rc != SQLITE_DONE || finish_rc != SQLITE_OK) {
    const int code = rc != SQLITE_DONE ? rc : finish_rc;
    const std::string message = sqlite3_errmsg(dest.get());
    dest.reset();
    RemoveDatabaseFiles(dest_path);
    if (cancelled) {
      throw CancelledError(fmt::format(
          "backup of '{}' to '{}' cancelled; the partial copy was removed", path(), dest_path));
    }
    throw DatabaseError(
        code, fmt::format("backup of '{}' to '{}' failed: {}", path(), dest_path, message));
  }
  dest.reset();
  SyncParentDirectory(dest_path);
  spdlog::info("storage: backed up '{}' to '{}' ({} pages)", path(), dest_path, total);
  return total;
}

void Database::Execute(const std::string& sql) {
  Translated("Database::Execute", [&] { impl_->db().exec(sql); });
}

QueryResult Database::Query(const std::string& sql, std::span<const SqlValue> parameters) {
  sqlite3* db = impl_->handle();
  sqlite3_stmt* raw = nullptr;
  const char* tail = nullptr;
  CheckSqlite(db,
              sqlite3_prepare_v2(db, sql.c_str(), static_cast<int>(sql.size() + 1), &raw, &tail),
              "Database::Query");
  std::unique_ptr<sqlite3_stmt, StatementFinalizer> statement(raw);
  if (statement == nullptr) {
    throw InvalidArgumentError("sql", "sql holds no statement");
  }
  for (; tail != nullptr && *tail != '\0'; ++tail) {
    if (*tail != ';' && *tail != ' ' && *tail != '\n' && *tail != '\t' && *tail != '\r') {
      throw InvalidArgumentError(
          "sql", fmt::format("sql must hold exactly one statement; found more after \"{}\"",
                             sqlite3_sql(statement.get())));
    }
  }
  if (!sqlite3_stmt_readonly(statement.get())) {
    throw InvalidArgumentError(
        "sql", fmt::format("Query runs read-only statements only; \"{}\" writes (use Execute)",
                           sqlite3_sql(statement.get())));
  }
  const int expected = sqlite3_bind_parameter_count(statement.get());
  if (static_cast<std::size_t>(expected) != parameters.size()) {
    throw InvalidArgumentError(
        "parameters", fmt::format("the statement takes {} parameters, {} were given", expected,
                                  parameters.size()));
  }
  for (std::size_t i = 0; i < parameters.size(); ++i) {
    CheckSqlite(db, BindValue(statement.get(), static_cast<int>(i) + 1, parameters[i]),
                "Database::Query binding a parameter");
  }
  QueryResult result;
  const int columns = sqlite3_column_count(statement.get());
  for (int c = 0; c < columns; ++c) {
    result.columns.emplace_back(sqlite3_column_name(statement.get(), c));
  }
  int rc;
  while ((rc = sqlite3_step(statement.get())) == SQLITE_ROW) {
    std::vector<SqlValue>& row = result.rows.emplace_back();
    row.reserve(static_cast<std::size_t>(columns));
    for (int c = 0; c < columns; ++c) {
      row.push_back(ColumnValue(statement.get(), c));
    }
  }
  if (rc != SQLITE_DONE) {
    CheckSqlite(db, rc, "Database::Query");
  }
  return result;
}

Transaction::Transaction(Database& db) : db_(db) {
  Connection& connection = ConnectionOf(db_);
  Translated("starting a transaction", [&] {
    if (sqlite3_get_autocommit(connection.handle())) {
      connection.db().exec("BEGIN IMMEDIATE");
    } else {
      savepoint_ = fmt::format("cellsrv_savepoint_{}", connection.NextSavepointId());
      connection.db().exec("SAVEPOINT " + savepoint_);
    }
  });
}

Transaction::~Transaction() {
  if (committed_) {
    return;
  }
  Connection& connection = ConnectionOf(db_);
  // SQLite may already have rolled back on its own (e.g. after SQLITE_FULL).
  if (sqlite3_get_autocommit(connection.handle())) {
    return;
  }
  const std::string sql = savepoint_.empty()
                              ? std::string("ROLLBACK")
                              : fmt::format("ROLLBACK TO {0}; RELEASE {0}", savepoint_);
  if (connection.db().tryExec(sql) != SQLITE_OK) {
    spdlog::error("storage: rollback on '{}' failed: {}", connection.path(),
                  sqlite3_errmsg(connection.handle()));
  }
}

void Transaction::Commit() {
  if (committed_) {
    throw std::logic_error("Transaction::Commit called twice");
  }
  Connection& connection = ConnectionOf(db_);
  Translated("committing a transaction", [&] {
    connection.db().exec(savepoint_.empty() ? std::string("COMMIT") : "RELEASE " + savepoint_);
  });
  committed_ = true;
}

}  // namespace cellsrv::storage
