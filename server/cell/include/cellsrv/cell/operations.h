#pragma once

// Long-running operations (docs/architecture.md "Operations", after AIP-151), independent of gRPC.
//
// Device arbitration: an operation declares the devices it holds ("robot", "scanner",
// "cameras/{id}") when it starts; while it runs no other operation can take them (Start throws
// kAborted with ROBOT_BUSY, SCANNER_BUSY or CAMERA_BUSY naming the holder), and the Cell refuses
// the synchronous commands that would use them the same way (HolderOf). Operations that hold
// nothing (a backup) run alongside anything.
//
// Threading: every public method is thread-safe. Each operation body runs on a thread of its own
// that the manager owns and joins; a body reports progress through its OperationContext and polls
// for cancellation.

#include <any>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <typeindex>
#include <vector>

#include "cellsrv/cell/errors.h"

namespace cellsrv {

using SystemTime = std::chrono::system_clock::time_point;

/// The devices an operation can hold.
inline constexpr char kRobotDevice[] = "robot";
inline constexpr char kScannerDevice[] = "scanner";
/// "cameras/{camera_id}".
std::string CameraDevice(const std::string& camera_id);
/// Throws Error kAborted with ROBOT_BUSY, SCANNER_BUSY or CAMERA_BUSY (by `device`), naming the
/// holding operation.
[[noreturn]] void ThrowDeviceBusy(const std::string& device, const std::string& operation_id);

/// A copy of an operation's state at one moment.
struct OperationSnapshot {
  std::string id;  ///< The resource id; the name is "operations/{id}".
  std::string kind;
  std::string target;
  std::string stage;
  double progress_percent = 0.0;  ///< 0 to 100.
  SystemTime create_time;
  SystemTime update_time;
  std::optional<SystemTime> end_time;
  bool moves_robot = false;               ///< It holds the robot.
  std::vector<std::string> held_devices;  ///< While it runs.
  std::string lease_id;   ///< The control lease it was started under (never shown to clients).
  bool detached = false;  ///< It keeps running when that lease ends.
  bool cancel_requested = false;
  /// Why it was cancelled: CANCELLED (a client asked), LEASE_ENDED (its control lease ended),
  /// SHUTTING_DOWN (the server stops).
  std::string cancel_reason;
  bool done = false;
  std::optional<OperationError> error;  ///< Set when done and failed (CANCELLED if cancelled).
  /// Set when done and succeeded: the body's result, of `result_type`. Shared by every snapshot,
  /// never changed: a calibration's result holds its sweeps' data, and Get() and List() copy
  /// snapshots under the manager's lock.
  std::shared_ptr<const std::any> response;
  std::type_index result_type = typeid(void);
  std::uint64_t version = 0;  ///< Increases with every change.

  std::string name() const { return "operations/" + id; }
};

/// What a running body sees of its operation.
class OperationContext {
 public:
  virtual ~OperationContext() = default;
  /// Publishes the current stage and progress (clamped to 0..100; never goes backwards).
  virtual void ReportProgress(const std::string& stage, double percent) = 0;
  /// True once a client asked to cancel; bodies check it between steps.
  virtual bool cancel_requested() const = 0;
  /// The operation's id (its name is "operations/{id}"): what its records are produced by.
  virtual std::string operation_id() const = 0;
  /// True once the server is shutting down (cancellation is requested then too). A body that
  /// waits for the hardware bounds its wait: a paused simulated clock may never bring it.
  virtual bool shutting_down() const = 0;
  /// CANCELLED, LEASE_ENDED or SHUTTING_DOWN once cancellation was requested, else empty.
  virtual std::string cancel_reason() const = 0;
  /// Throws Error(kCancelled) with the cancel reason when cancellation was requested.
  void ThrowIfCancelled(const std::string& what = "the operation") const {
    if (cancel_requested()) ThrowCancelled(what);
  }
  /// Throws Error(kCancelled, cancel_reason()) saying `what` was cancelled and why.
  [[noreturn]] void ThrowCancelled(const std::string& what) const;
};

/// Starts, tracks and cancels operations.
class OperationManager {
 public:
  struct StartOptions {
    std::string kind;    ///< e.g. "backup_database"; required.
    std::string target;  ///< The resource the operation works on, may be empty.
    /// The result type the body returns (see Cell::OperationKinds); required.
    std::type_index result_type = typeid(void);
    std::vector<std::string> devices;  ///< Held exclusively while it runs.
    std::string lease_id;              ///< The control lease it runs under, or empty.
    bool detached = false;             ///< Keeps running when that lease ends.
  };
  /// The work. Returns the result (a value of `result_type`, converted at the API edge), or
  /// throws; the exception is described by DescribeCurrentException(). A result of another type
  /// ends the operation kInternal (RESULT_TYPE_MISMATCH).
  using Body = std::function<std::any(OperationContext&)>;

  /// `max_finished` finished operations are kept for Get/List; older ones are forgotten.
  explicit OperationManager(std::size_t max_finished = 1000);
  ~OperationManager();
  OperationManager(const OperationManager&) = delete;
  OperationManager& operator=(const OperationManager&) = delete;

  /// Starts `body` on a thread of its own and returns its first snapshot.
  /// Throws Error kAborted (ROBOT_BUSY, SCANNER_BUSY, CAMERA_BUSY) when a running operation holds
  /// one of `devices`, kUnavailable (SHUTTING_DOWN) after Shutdown(), kInvalidArgument without a
  /// kind or result type.
  OperationSnapshot Start(const StartOptions& options, Body body);

  /// The operation's latest state; throws Error kNotFound (OPERATION_NOT_FOUND).
  OperationSnapshot Get(const std::string& id) const;
  /// All known operations, newest first.
  std::vector<OperationSnapshot> List() const;
  /// Requests cancellation (no-op when already done) and returns the latest state.
  OperationSnapshot Cancel(const std::string& id);
  /// Blocks until the operation's version exceeds `after_version` (a change), it is done, the
  /// deadline passes, or the manager shuts down; returns the latest state. Throws kNotFound.
  OperationSnapshot WaitForChange(const std::string& id, std::uint64_t after_version,
                                  std::chrono::steady_clock::time_point deadline) const;
  /// Blocks until done, the deadline passes or shutdown; returns the latest state.
  OperationSnapshot WaitDone(const std::string& id,
                             std::chrono::steady_clock::time_point deadline) const;

  /// Ids of the running operations, and of the one that moves the robot (empty if none).
  std::vector<std::string> Running() const;
  std::string MotionOperation() const;
  /// The operation holding `device`, or empty.
  std::string HolderOf(const std::string& device) const;
  /// Every held device and its operation, by device name.
  std::map<std::string, std::string> DeviceHolds() const;
  /// Requests cancellation of the running operations started under `lease_id` and not
  /// detached; returns their ids.
  std::vector<std::string> CancelAttachedTo(const std::string& lease_id);

  /// Refuses new operations, requests cancellation of running ones, wakes every waiter and
  /// joins the bodies' threads. Idempotent.
  void Shutdown();
  bool shutting_down() const;

 private:
  struct Entry;
  class Context;

  std::shared_ptr<Entry> Find(const std::string& id) const;  // requires mutex_
  void Finish(Entry& entry, std::optional<OperationError> error, std::any response);
  void ReapFinishedThreads();  // requires mutex_
  std::string NewId();         // requires mutex_

  mutable std::mutex mutex_;
  mutable std::condition_variable changed_;
  std::map<std::string, std::shared_ptr<Entry>> entries_;
  std::vector<std::string> order_;  // ids, oldest first
  std::size_t max_finished_;
  std::uint64_t next_serial_ = 1;
  std::map<std::string, std::string> holds_;  // device -> operation id
  bool shutting_down_ = false;
};

}  // namespace cellsrv
