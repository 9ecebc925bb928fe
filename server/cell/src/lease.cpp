#include "cellsrv/cell/lease.h"

#include <random>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "cellsrv/cell/errors.h"

namespace cellsrv {

namespace {

// A lease id is a bearer credential for the commands that move the robot, so it must not be
// guessable: 128 bits from the operating system's entropy source (no simulation here, so no
// seed).
std::string NewLeaseId() {
  std::random_device entropy;
  std::string id = "lease-";
  for (int i = 0; i < 4; ++i) id += fmt::format("{:08x}", entropy());
  return id;
}

}  // namespace

const char* LeaseEndReasonName(LeaseEndReason reason) {
  switch (reason) {
    case LeaseEndReason::kReleased:
      return "released";
    case LeaseEndReason::kStreamEnded:
      return "stream ended";
    case LeaseEndReason::kHeartbeatTimeout:
      return "heartbeat timeout";
    case LeaseEndReason::kShutdown:
      return "shutdown";
  }
  return "unknown";
}

ControlLease::ControlLease(Clock& clock, LeaseSettings settings, OnEnd on_end)
    : clock_(clock), settings_(settings), on_end_(std::move(on_end)) {
  if (settings_.timeout <= std::chrono::milliseconds(0)) {
    throw Error(
        ErrorCode::kInvalidArgument, "INVALID_LEASE_TIMEOUT",
        fmt::format("the lease timeout must be positive, got {} ms", settings_.timeout.count()),
        "lease_timeout_ms");
  }
  watchdog_ = std::thread([this] { Watch(); });
}

ControlLease::~ControlLease() { Shutdown(); }

std::string ControlLease::Acquire(const std::string& client_name, const std::string& peer) {
  if (client_name.empty() || client_name.size() > 100) {
    throw Error(ErrorCode::kInvalidArgument, "INVALID_CLIENT_NAME",
                fmt::format("client_name must be 1 to 100 characters, got {}", client_name.size()),
                "client_name");
  }
  for (const char c : client_name) {
    if (c < 0x20 || c == 0x7f) {
      throw Error(ErrorCode::kInvalidArgument, "INVALID_CLIENT_NAME",
                  "client_name must be printable characters", "client_name");
    }
  }
  std::lock_guard lock(mutex_);
  if (shut_down_) {
    throw Error(ErrorCode::kUnavailable, "SHUTTING_DOWN",
                "the server is shutting down and grants no lease");
  }
  if (!lease_id_.empty()) {
    throw Error(ErrorCode::kFailedPrecondition, "LEASE_HELD",
                fmt::format("the control lease is held by '{}' ({}) since its grant; one holder "
                            "at a time",
                            holder_.client_name, holder_.peer));
  }
  lease_id_ = NewLeaseId();
  holder_ = LeaseHolder{client_name, peer, std::chrono::system_clock::now(), clock_.now(), 0};
  last_heartbeat_ = std::chrono::steady_clock::now();
  spdlog::info("control lease granted to '{}' ({})", client_name, peer);
  return lease_id_;
}

bool ControlLease::Heartbeat(const std::string& lease_id) {
  std::lock_guard lock(mutex_);
  if (lease_id.empty() || lease_id != lease_id_) return false;
  last_heartbeat_ = std::chrono::steady_clock::now();
  holder_.last_heartbeat_cell_time = clock_.now();
  ++holder_.heartbeats;
  return true;
}

void ControlLease::End(const std::string& lease_id, LeaseEndReason reason) {
  std::unique_lock lock(mutex_);
  if (lease_id.empty() || lease_id != lease_id_) return;
  EndLocked(lock, reason);
}

void ControlLease::EndLocked(std::unique_lock<std::mutex>& lock, LeaseEndReason reason) {
  const std::string id = std::exchange(lease_id_, std::string());
  LeaseEnd end;
  end.client_name = holder_.client_name;
  end.reason = reason;
  end.last_heartbeat_cell_time = holder_.last_heartbeat_cell_time;
  end.end_cell_time = clock_.now();
  lock.unlock();
  on_end_(id, end);
  spdlog::log(reason == LeaseEndReason::kReleased ? spdlog::level::info : spdlog::level::warn,
              "control lease of '{}' ended ({}); robot {}, {} operation(s) cancelled",
              end.client_name, LeaseEndReasonName(reason),
              end.robot_stopped ? "stopped" : "not stopped", end.cancelled_operations.size());
  lock.lock();
  last_end_ = std::move(end);
}

void ControlLease::Require(const std::string& lease_id, const std::string& command) const {
  std::lock_guard lock(mutex_);
  if (!lease_id.empty() && lease_id == lease_id_) return;
  const std::string who = lease_id_.empty() ? std::string("nobody holds it")
                                            : fmt::format("'{}' holds it", holder_.client_name);
  throw Error(ErrorCode::kFailedPrecondition, "LEASE_REQUIRED",
              fmt::format("{} needs the cell's control lease ({}): take it with "
                          "CellService.KeepControl and send its id as metadata 'cell-lease-id'{}",
                          command, who,
                          lease_id.empty() ? "" : "; the lease id sent is not the current lease"));
}

std::optional<LeaseHolder> ControlLease::holder() const {
  std::lock_guard lock(mutex_);
  if (lease_id_.empty()) return std::nullopt;
  return holder_;
}

std::optional<LeaseEnd> ControlLease::last_end() const {
  std::lock_guard lock(mutex_);
  return last_end_;
}

void ControlLease::Watch() {
  std::unique_lock lock(mutex_);
  while (!shut_down_) {
    if (!lease_id_.empty() &&
        std::chrono::steady_clock::now() - last_heartbeat_ > settings_.timeout) {
      EndLocked(lock, LeaseEndReason::kHeartbeatTimeout);
      continue;
    }
    stop_.wait_for(lock, settings_.watchdog_period);
  }
}

void ControlLease::Shutdown() {
  {
    std::unique_lock lock(mutex_);
    if (shut_down_) return;
    shut_down_ = true;
    if (!lease_id_.empty()) EndLocked(lock, LeaseEndReason::kShutdown);
  }
  stop_.notify_all();
  if (watchdog_.joinable()) watchdog_.join();
}

}  // namespace cellsrv
