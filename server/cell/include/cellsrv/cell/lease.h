#pragma once

// The cell's control lease and its deadman (docs/architecture.md "Leases and arbitration").
//
// One client at a time holds the lease; commands that move the robot or change a device need
// it (Require). The holder keeps it alive with heartbeats; when the holder releases it, its
// stream ends, or no heartbeat arrives for `timeout`, the lease ends and `on_end` runs: the Cell
// stops the robot and cancels the operations started under the lease. The timeout is wall time,
// measured by a watchdog thread that polls every few milliseconds: it watches a client, which
// lives in wall time (at a real-time factor of 1 the simulated cell's time is the same).
//
// Threading: every method is thread-safe. `on_end` runs on the thread that ended the lease (the
// watchdog, a stream handler, Shutdown), outside the lease's lock, once per lease.

#include <chrono>
#include <condition_variable>
#include <functional>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "cellsrv/cell/operations.h"
#include "cellsrv/drivers/cell_time.h"
#include "cellsrv/drivers/clock.h"

namespace cellsrv {

struct LeaseSettings {
  std::chrono::milliseconds timeout{200};        ///< [wall time] heartbeats must come this often
  std::chrono::milliseconds watchdog_period{2};  ///< [wall time] how often the deadman looks
};

struct LeaseHolder {
  std::string client_name;
  std::string peer;  ///< e.g. "ipv4:127.0.0.1:41234"
  SystemTime acquire_time;
  CellTime last_heartbeat_cell_time{};
  std::uint64_t heartbeats = 0;
};

enum class LeaseEndReason { kReleased, kStreamEnded, kHeartbeatTimeout, kShutdown };
const char* LeaseEndReasonName(LeaseEndReason reason);

/// How a lease ended and what the deadman did.
struct LeaseEnd {
  std::string client_name;
  LeaseEndReason reason = LeaseEndReason::kReleased;
  CellTime last_heartbeat_cell_time{};
  CellTime end_cell_time{};
  bool robot_stopped = false;
  std::vector<std::string> cancelled_operations;  ///< Operation ids.
};

class ControlLease {
 public:
  /// The deadman's action for the lease `lease_id` that just ended; fills in `robot_stopped` and
  /// `cancelled_operations` of `end`. Must not throw.
  using OnEnd = std::function<void(const std::string& lease_id, LeaseEnd& end)>;

  ControlLease(Clock& clock, LeaseSettings settings, OnEnd on_end);
  /// Ends a held lease (kShutdown) and stops the watchdog.
  ~ControlLease();
  ControlLease(const ControlLease&) = delete;
  ControlLease& operator=(const ControlLease&) = delete;

  const LeaseSettings& settings() const { return settings_; }

  /// Grants the lease and returns its id (unguessable). Throws Error kFailedPrecondition
  /// (LEASE_HELD, naming the holder) while another holds it, kInvalidArgument (field
  /// `client_name`) for an empty or over-long name, kUnavailable after Shutdown().
  std::string Acquire(const std::string& client_name, const std::string& peer);
  /// Records a heartbeat; false when `lease_id` no longer holds the lease (it ended).
  bool Heartbeat(const std::string& lease_id);
  /// Ends the lease if `lease_id` holds it (no-op otherwise).
  void End(const std::string& lease_id, LeaseEndReason reason);
  /// Throws Error kFailedPrecondition (LEASE_REQUIRED) unless `lease_id` holds the lease;
  /// `command` names what needed it in the message.
  void Require(const std::string& lease_id, const std::string& command) const;

  std::optional<LeaseHolder> holder() const;
  std::optional<LeaseEnd> last_end() const;

  /// Ends a held lease (kShutdown) and refuses new ones. Idempotent.
  void Shutdown();

 private:
  void Watch();
  // Ends the current lease; requires `lock` held on mutex_ and releases it before on_end_.
  void EndLocked(std::unique_lock<std::mutex>& lock, LeaseEndReason reason);

  Clock& clock_;
  const LeaseSettings settings_;
  OnEnd on_end_;
  mutable std::mutex mutex_;
  std::condition_variable stop_;
  std::string lease_id_;  // empty: nobody holds the lease
  LeaseHolder holder_;
  std::chrono::steady_clock::time_point last_heartbeat_;
  std::optional<LeaseEnd> last_end_;
  bool shut_down_ = false;
  std::thread watchdog_;
};

}  // namespace cellsrv
