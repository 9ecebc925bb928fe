#include "cellsrv/cell/cell.h"

#include <cmath>
#include <ctime>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "cell_internal.h"
#include "cellsrv/cell/version.h"
#include "cellsrv/storage/calibration_repository.h"
#include "cellsrv/storage/database.h"
#include "cellsrv/storage/errors.h"
#include "cellsrv/storage/resources.h"

namespace cellsrv {

CellKind ParseCellKind(const std::string& text) {
  if (text == "mock") return CellKind::kMock;
  if (text == "hardware") return CellKind::kHardware;
  throw Error(ErrorCode::kInvalidArgument, "UNKNOWN_CELL_KIND",
              fmt::format("cell kind must be 'mock' or 'hardware', got '{}'", text), "cell_kind");
}

const char* CellKindName(CellKind kind) { return kind == CellKind::kMock ? "mock" : "hardware"; }

const char* Cell::version() { return kCellServerVersion; }

const std::vector<OperationKind>& Cell::OperationKinds() {
  static const std::vector<OperationKind> kinds{
      {"backup_database", typeid(BackupResult)},
      {"move_to", typeid(MoveResult)},
      {"scan", typeid(ScanResult)},
      {"calibrate_laser", typeid(LaserCalibrationResult)},
      {"calibrate_tool", typeid(ToolCalibrationResult)},
      {"calibrate_overhead_camera", typeid(OverheadCalibrationResult)},
      {"verify_calibration", typeid(VerifyCalibrationResult)},
      {"teach_coarse_path", typeid(CoarseTeachResult)},
      {"teach_fine_path", typeid(FineTeachResult)},
      {"align_sensor", typeid(AlignSensorResult)},
      {"create_reference_part", typeid(ReferencePartResult)},
      {"localise_part", typeid(LocaliseResult)},
      {"capture_table_background", typeid(TableBackgroundResult)},
      {"execute_path", typeid(ExecuteResult)},
  };
  return kinds;
}

std::type_index OperationResultType(const std::string& kind) {
  for (const auto& k : Cell::OperationKinds()) {
    if (k.kind == kind) return k.result_type;
  }
  throw Error(ErrorCode::kInternal, "UNKNOWN_OPERATION_KIND",
              fmt::format("operation kind '{}' is not in Cell::OperationKinds()", kind));
}

Cell::Cell(const Options& options, std::unique_ptr<storage::Database> database,
           std::unique_ptr<CellHardware> hardware)
    : options_(options),
      start_time_(std::chrono::system_clock::now()),
      database_(std::move(database)),
      database_path_(database_->path()),
      hardware_(std::move(hardware)),
      lease_(hardware_->clock(), options.lease,
             [this](const std::string& lease_id, LeaseEnd& end) { OnLeaseEnd(lease_id, end); }) {
  hardware_->Start();
  // The active tool calibration is the controller's tool, across restarts too.
  try {
    const storage::Calibration tool =
        storage::CalibrationRepository(*database_).GetActive(storage::CalibrationKind::kTool);
    hardware_->robot().SetTool(*tool.T_wrist_x);
    spdlog::info("tool: calibrations/{} (active)", tool.id);
  } catch (const storage::NotFoundError&) {
    // No tool calibration yet: the controller keeps its own tool.
  }
  paired_scans_ = std::make_unique<PairedScans>(hardware_->scanner(), hardware_->robot(),
                                                hardware_->clock(), options.scans);
  paired_scans_->Start();
}

Cell::~Cell() { Shutdown(); }

void Cell::OnLeaseEnd(const std::string& lease_id, LeaseEnd& end) {
  end.cancelled_operations = operations_.CancelAttachedTo(lease_id);
  // A detached operation that holds the robot keeps it; anything else the lease's holder set
  // in motion (a jog, an attached move) stops.
  const std::string holder = operations_.HolderOf(kRobotDevice);
  bool detached_motion = false;
  if (!holder.empty()) {
    try {
      detached_motion = operations_.Get(holder).detached;
    } catch (const Error&) {
      // It ended in between.
    }
  }
  if (!detached_motion) {
    hardware_->robot().Stop();
    end.robot_stopped = true;
  }
}

int Cell::database_schema_version() {
  return WithDatabase([](storage::Database& db) { return db.schema_version(); });
}

CellStatus Cell::Status() const {
  CellStatus status;
  status.running_operations = operations_.Running();
  status.motion_operation = operations_.MotionOperation();
  status.device_holds = operations_.DeviceHolds();
  status.lease = lease_.holder();
  status.last_lease_end = lease_.last_end();
  status.lease_timeout = lease_.settings().timeout;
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
      {.kind = "backup_database",
       .target = dest.string(),
       .result_type = OperationResultType("backup_database")},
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
          context.ThrowIfCancelled("the backup");
        } catch (const storage::CancelledError&) {
          std::error_code ignored;
          std::filesystem::remove(partial, ignored);
          context.ThrowCancelled("the backup");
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

CellDuration Cell::robot_settle_time() const { return hardware_->robot().settle_time(); }

CameraFrame Cell::GrabImage(const std::string& camera_id) {
  Camera* camera = nullptr;
  {
    std::lock_guard lock(devices_mutex_);
    camera = &hardware_->camera(camera_id);
    if (const auto holder = operations_.HolderOf(CameraDevice(camera_id)); !holder.empty()) {
      ThrowDeviceBusy(CameraDevice(camera_id), holder);
    }
  }
  return camera->Grab();
}

void Cell::CheckCommand(const CommandContext& command, const std::string& what,
                        const std::string& device) const {
  // The holder first: a caller learns that the device is busy, and with whom, before it is
  // told it lacks the lease.
  if (const auto holder = operations_.HolderOf(device); !holder.empty()) {
    ThrowDeviceBusy(device, holder);
  }
  lease_.Require(command.lease_id, what);
}

bool Cell::Detach(const CommandContext& command) const {
  if (command.detach && !options_.allow_detached_operations) {
    throw Error(ErrorCode::kFailedPrecondition, "DETACH_NOT_ALLOWED",
                "this server does not start operations detached from the control lease "
                "(configuration allow_detached_operations = false)");
  }
  return command.detach;
}

ScannerMode Cell::StartProfileScanner(double rate_hz, const CommandContext& command) {
  std::lock_guard lock(devices_mutex_);
  CheckCommand(command, "StartProfileScanner", kScannerDevice);
  ProfileScanner& scanner = hardware_->scanner();
  const double max_rate = scanner.info().max_rate_hz;
  if (!std::isfinite(rate_hz) || rate_hz <= 0.0 || rate_hz > max_rate) {
    throw Error(
        ErrorCode::kInvalidArgument, "INVALID_RATE",
        fmt::format("rate_hz must be greater than 0 and at most {}, got {}", max_rate, rate_hz),
        "rate_hz");
  }
  if (scanner.mode() == ScannerMode::kFreeRunning) {
    throw Error(ErrorCode::kFailedPrecondition, "SCANNER_RUNNING",
                "the scanner is free-running already; stop it (StopProfileScanner) first");
  }
  scanner.StartFreeRunning(rate_hz);
  return scanner.mode();
}

ScannerMode Cell::StopProfileScanner(const CommandContext& command) {
  std::lock_guard lock(devices_mutex_);
  CheckCommand(command, "StopProfileScanner", kScannerDevice);
  hardware_->scanner().StopFreeRunning();
  return hardware_->scanner().mode();
}

ScanSample Cell::TriggerProfile(bool wait_for_pose, const CommandContext& command) {
  Profile profile;
  {
    std::lock_guard lock(devices_mutex_);
    CheckCommand(command, "TriggerProfile", kScannerDevice);
    ProfileScanner& scanner = hardware_->scanner();
    if (scanner.mode() == ScannerMode::kFreeRunning) {
      throw Error(ErrorCode::kFailedPrecondition, "SCANNER_RUNNING",
                  "the scanner is free-running; stop it (StopProfileScanner) before triggering");
    }
    profile = scanner.Snapshot();
    paired_scans_->AddSnapshot(profile);
  }
  if (!wait_for_pose) return ScanSample{std::move(profile), std::nullopt};
  return internal::WaitForLatchedPose(*paired_scans_, profile.sequence,
                                      options_.scans.pose_timeout);
}

void Cell::Shutdown() {
  lease_.Shutdown();
  operations_.Shutdown();
  if (paired_scans_) paired_scans_->Stop();
  hardware_->Stop();
}

}  // namespace cellsrv
