#pragma once

// Long-running operations (DESIGN.md "Long-running work", AIP-151), independent of gRPC.
//
// Threading: every public method is thread-safe. Each operation body runs on a thread of its own
// that the manager owns and joins; a body reports progress through its OperationContext and polls
// for cancellation. At most one operation that moves the robot runs at a time; any number of
// others run alongside.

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
#include <vector>

#include "server/cell/errors.h"

namespace cellsrv {

using SystemTime = std::chrono::system_clock::time_point;

/// Why an operation failed (or CANCELLED when it was cancelled).
struct OperationError {
  ErrorCode code = ErrorCode::kInternal;
  std::string reason;   ///< UPPER_SNAKE, e.g. "CANCELLED", "LASER_CALIBRATION_DIVERGED".
  std::string message;  ///< For developers, in English.
};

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
  bool moves_robot = false;
  bool cancel_requested = false;
  bool done = false;
  std::optional<OperationError> error;  ///< Set when done and failed.
  std::any response;                    ///< Set when done and succeeded; the body's result.
  std::uint64_t version = 0;            ///< Increases with every change.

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
  /// Throws Error(kCancelled) when cancellation was requested.
  void ThrowIfCancelled() const {
    if (cancel_requested()) throw Error(ErrorCode::kCancelled, "CANCELLED", "cancelled on request");
  }
};

/// Starts, tracks and cancels operations.
class OperationManager {
 public:
  struct StartOptions {
    std::string kind;          ///< e.g. "backup_database"; required.
    std::string target;        ///< The resource the operation works on, may be empty.
    bool moves_robot = false;  ///< Such operations are exclusive.
  };
  /// The work. Returns the result (any copyable type, converted at the API edge; an empty any
  /// means "no result payload"), or throws: Error keeps its code and reason, any other exception
  /// becomes kInternal.
  using Body = std::function<std::any(OperationContext&)>;

  /// `max_finished` finished operations are kept for Get/List; older ones are forgotten.
  explicit OperationManager(std::size_t max_finished = 1000);
  ~OperationManager();
  OperationManager(const OperationManager&) = delete;
  OperationManager& operator=(const OperationManager&) = delete;

  /// Starts `body` on a thread of its own and returns its first snapshot.
  /// Throws Error kAborted (reason ROBOT_BUSY) when `moves_robot` and another motion operation
  /// runs, kUnavailable (SHUTTING_DOWN) after Shutdown(), kInvalidArgument without a kind.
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
  std::string motion_id_;
  bool shutting_down_ = false;
};

}  // namespace cellsrv
