#include "server/cell/cell.h"

#include <ctime>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "cellsrv/storage/database.h"
#include "cellsrv/storage/errors.h"
#include "cellsrv/storage/resources.h"
#include "server/cell/version.h"

namespace cellsrv {

CellKind ParseCellKind(const std::string& text) {
  if (text == "mock") return CellKind::kMock;
  if (text == "hardware") return CellKind::kHardware;
  throw Error(ErrorCode::kInvalidArgument, "UNKNOWN_CELL_KIND",
              fmt::format("cell kind must be 'mock' or 'hardware', got '{}'", text), "cell_kind");
}

const char* CellKindName(CellKind kind) { return kind == CellKind::kMock ? "mock" : "hardware"; }

const char* Cell::version() { return kCellServerVersion; }

Cell::Cell(const Options& options, std::unique_ptr<storage::Database> database,
           std::unique_ptr<CellHardware> hardware)
    : options_(options),
      start_time_(std::chrono::system_clock::now()),
      database_(std::move(database)),
      database_path_(database_->path()),
      hardware_(std::move(hardware)) {
  hardware_->Start();
}

Cell::~Cell() { Shutdown(); }

int Cell::database_schema_version() {
  return WithDatabase([](storage::Database& db) { return db.schema_version(); });
}

CellStatus Cell::Status() const {
  CellStatus status;
  status.running_operations = operations_.Running();
  status.motion_operation = operations_.MotionOperation();
  bool fault = false;
  for (const Driver* d : hardware_->drivers()) fault = fault || d->state() == Lifecycle::kFault;
  if (operations_.shutting_down()) {
    status.mode = CellMode::kShuttingDown;
  } else if (fault) {
    status.mode = CellMode::kFault;
  } else if (!status.running_operations.empty()) {
    status.mode = CellMode::kBusy;
  }
  return status;
}

std::vector<DriverStatus> Cell::Drivers() const {
  std::vector<DriverStatus> out;
  for (const Driver* d : hardware_->drivers()) {
    out.push_back({d->id(), d->type(), d->model(), d->state(), d->fault_reason()});
  }
  return out;
}

OperationSnapshot Cell::StartBackup(const std::string& requested_id) {
  std::string id = requested_id;
  if (id.empty()) {
    const std::time_t now = std::chrono::system_clock::to_time_t(std::chrono::system_clock::now());
    std::tm utc{};
    gmtime_r(&now, &utc);
    char stamp[32];
    std::strftime(stamp, sizeof stamp, "cell-%Y%m%d-%H%M%S", &utc);
    id = stamp;
  }
  storage::ValidateResourceId("backup_id", id);
  const auto dir = options_.data_dir / "backups";
  const auto dest = dir / (id + ".sqlite3");
  if (std::filesystem::exists(dest)) {
    throw Error(ErrorCode::kAlreadyExists, "BACKUP_EXISTS",
                fmt::format("backup '{}' exists already at {}", id, dest.string()), "backup_id");
  }
  return operations_.Start(
      {.kind = "backup_database", .target = dest.string(), .moves_robot = false},
      [this, dir, dest](OperationContext& context) -> std::any {
        std::filesystem::create_directories(dir);
        const auto partial = std::filesystem::path(dest.string() + ".partial");
        BackupResult result;
        try {
          result.page_count = WithDatabase([&](storage::Database& db) {
            return db.Backup(partial.string(), options_.backup_pages_per_step,
                             [&](std::int64_t copied, std::int64_t total) {
                               context.ReportProgress("copying pages",
                                                      total > 0
                                                          ? 100.0 * static_cast<double>(copied) /
                                                                static_cast<double>(total)
                                                          : 0.0);
                               return !context.cancel_requested();
                             });
          });
          context.ThrowIfCancelled();
        } catch (const storage::CancelledError&) {
          throw Error(ErrorCode::kCancelled, "CANCELLED", "backup cancelled on request");
        } catch (...) {
          std::error_code ignored;
          std::filesystem::remove(partial, ignored);
          throw;
        }
        // The copy appears under its final name only once complete.
        std::filesystem::rename(partial, dest);
        result.path = dest.string();
        result.size_bytes = static_cast<std::int64_t>(std::filesystem::file_size(dest));
        return result;
      });
}

void Cell::Shutdown() {
  operations_.Shutdown();
  hardware_->Stop();
}

}  // namespace cellsrv
