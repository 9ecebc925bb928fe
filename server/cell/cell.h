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
#include <variant>
#include <vector>

#include "cellsrv/drivers/robot.h"
#include "server/cell/hardware.h"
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

struct DriverStatus {
  std::string id;
  std::string type;
  std::string model;
  Lifecycle state = Lifecycle::kUnconfigured;
  std::string fault_reason;
};

/// A MoveTo request in the core's units.
struct MoveRequest {
  /// Joint positions [rad], or a tool-centre-point pose T_base_tool of the active tool.
  std::variant<JointVector, Pose> target;
  bool linear = false;           ///< Straight line of the TCP (needs a pose target).
  double speed_fraction = 0.25;  ///< Joint motion: (0, 1] of each joint's maximum speed.
  double speed_mm_per_s = 50.0;  ///< Linear motion: (0, 250].
};

/// Result of a move_to operation.
struct MoveResult {
  RobotState final_state;
  double position_error_mm = 0.0;  ///< Reached TCP position vs target (nominal kinematics).
};

/// Result of Cell::Stop.
struct StopResult {
  RobotState state;
  std::string cancelled_operation;  ///< Operation id, or empty.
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

  /// Starts the hardware (drivers ACTIVE, clock running). Throws DriverError if it cannot.
  Cell(const Options& options, std::unique_ptr<storage::Database> database,
       std::unique_ptr<CellHardware> hardware);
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
  std::vector<DriverStatus> Drivers() const;

  CellHardware& hardware() { return *hardware_; }
  Robot& robot() { return hardware_->robot(); }

  /// Validates the target (reach, joint limits, singularities on linear paths, speeds) and
  /// starts the motion and its move_to operation. Throws before anything moves: Error
  /// kInvalidArgument naming the field for bad speeds or a linear move to joints, DriverError
  /// (kOutOfReach, kJointLimit, kSingular, kNotActive, ...) from the robot, Error kAborted
  /// (ROBOT_BUSY) while another motion operation or a jog runs. Cancelling the operation stops
  /// the robot.
  OperationSnapshot StartMoveTo(const MoveRequest& request);
  /// Hold-to-run jog; Error kAborted (ROBOT_BUSY) while a motion operation runs.
  RobotState Jog(const JogCommand& command);
  /// Controlled stop; always allowed. Cancels the motion operation, if any.
  StopResult Stop();
  RobotState ResetProtectiveStop();
  /// Error kAborted (ROBOT_BUSY) while a motion operation runs.
  RobotState SetTool(const Pose& T_wrist_tool);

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
  std::unique_ptr<CellHardware> hardware_;
  // Serialises starting motion (MoveTo, Jog, SetTool) against the motion-operation slot.
  std::mutex motion_mutex_;
  OperationManager operations_;
};

}  // namespace cellsrv
