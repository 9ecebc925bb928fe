#pragma once

// The Cell owns the hardware drivers and the cell's database, arbitrates motion and runs the
// long-running operations. It knows nothing of gRPC; server/api is its only caller.
//
// Threading: all methods are thread-safe. Database access goes through WithDatabase(), which
// serialises callers on one connection.

#include <filesystem>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "server/cell/operations.h"

namespace cellsrv {
namespace storage {
class Database;
}

enum class CellKind { kMock, kHardware };

/// Parses "mock" or "hardware"; throws Error kInvalidArgument naming the value otherwise.
CellKind ParseCellKind(const std::string& text);
const char* CellKindName(CellKind kind);

enum class CellMode { kIdle, kBusy, kFault, kShuttingDown };

struct CellStatus {
  CellMode mode = CellMode::kIdle;
  std::vector<std::string> running_operations;  ///< Operation ids.
  std::string motion_operation;                 ///< Operation id, or empty.
};

/// Result of a backup_database operation.
struct BackupResult {
  std::string path;
  std::int64_t size_bytes = 0;
  std::int64_t page_count = 0;
};

class Cell {
 public:
  struct Options {
    CellKind kind = CellKind::kMock;
    std::filesystem::path data_dir = "var";  ///< Backups go to data_dir/backups.
    int backup_pages_per_step = 256;         ///< Progress granularity of backups.
  };

  Cell(const Options& options, std::unique_ptr<storage::Database> database);
  ~Cell();
  Cell(const Cell&) = delete;
  Cell& operator=(const Cell&) = delete;

  CellKind kind() const { return options_.kind; }
  SystemTime start_time() const { return start_time_; }
  /// The server's version (CMake project version).
  static const char* version();

  OperationManager& operations() { return operations_; }
  const OperationManager& operations() const { return operations_; }

  /// Runs `fn` with exclusive use of the database connection.
  template <typename F>
  auto WithDatabase(F&& fn) {
    std::lock_guard lock(database_mutex_);
    return fn(*database_);
  }
  std::string database_path() const { return database_path_; }
  int database_schema_version();

  CellStatus Status() const;

  /// Starts an online copy of the database into data_dir/backups/<backup_id>.sqlite3. An empty
  /// id becomes "cell-YYYYMMDD-HHMMSS". Throws kInvalidArgument (field `backup_id`) for a bad id
  /// and kAlreadyExists when that file exists.
  OperationSnapshot StartBackup(const std::string& backup_id);

  /// Stops accepting work, cancels running operations and waits for them.
  void Shutdown();

 private:
  Options options_;
  SystemTime start_time_;
  std::mutex database_mutex_;
  std::unique_ptr<storage::Database> database_;
  std::string database_path_;
  OperationManager operations_;
};

}  // namespace cellsrv
