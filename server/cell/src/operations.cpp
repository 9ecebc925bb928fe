#include "cellsrv/cell/operations.h"

#include <algorithm>
#include <exception>
#include <utility>

#include <fmt/format.h>
#include <fmt/ranges.h>
#include <spdlog/spdlog.h>

namespace cellsrv {

std::string CameraDevice(const std::string& camera_id) { return "cameras/" + camera_id; }

void ThrowDeviceBusy(const std::string& device, const std::string& operation_id) {
  const char* reason = device == kRobotDevice     ? "ROBOT_BUSY"
                       : device == kScannerDevice ? "SCANNER_BUSY"
                                                  : "CAMERA_BUSY";
  throw Error(ErrorCode::kAborted, reason,
              fmt::format("operations/{} holds the {}; wait for it or cancel it first",
                          operation_id, device));
}

void OperationContext::ThrowCancelled(const std::string& what) const {
  std::string reason = cancel_reason();
  if (reason.empty()) reason = "CANCELLED";
  const char* why = reason == "LEASE_ENDED"     ? "its control lease ended"
                    : reason == "SHUTTING_DOWN" ? "the server is shutting down"
                                                : "cancelled on request";
  throw Error(ErrorCode::kCancelled, reason, fmt::format("{} was cancelled: {}", what, why));
}

struct OperationManager::Entry {
  OperationSnapshot state;
  std::thread thread;
  bool thread_finished = false;
};

// The body's view. It holds the entry alive and locks the manager's mutex to publish changes.
class OperationManager::Context final : public OperationContext {
 public:
  Context(OperationManager& manager, std::shared_ptr<Entry> entry)
      : manager_(manager), entry_(std::move(entry)) {}

  void ReportProgress(const std::string& stage, double percent) override {
    std::lock_guard lock(manager_.mutex_);
    auto& s = entry_->state;
    const double clamped = std::clamp(percent, 0.0, 100.0);
    if (s.stage == stage && s.progress_percent >= clamped) return;
    s.stage = stage;
    s.progress_percent = std::max(s.progress_percent, clamped);
    s.update_time = std::chrono::system_clock::now();
    ++s.version;
    manager_.changed_.notify_all();
  }

  bool cancel_requested() const override {
    std::lock_guard lock(manager_.mutex_);
    return entry_->state.cancel_requested;
  }

  std::string operation_id() const override {
    std::lock_guard lock(manager_.mutex_);
    return entry_->state.id;
  }

  bool shutting_down() const override {
    std::lock_guard lock(manager_.mutex_);
    return manager_.shutting_down_;
  }

  std::string cancel_reason() const override {
    std::lock_guard lock(manager_.mutex_);
    return entry_->state.cancel_reason;
  }

 private:
  OperationManager& manager_;
  std::shared_ptr<Entry> entry_;
};

OperationManager::OperationManager(std::size_t max_finished) : max_finished_(max_finished) {}

OperationManager::~OperationManager() { Shutdown(); }

std::string OperationManager::NewId() {
  // Unique across restarts without any randomness: the start time in ms (base 36) and a serial.
  const auto ms = std::chrono::duration_cast<std::chrono::milliseconds>(
                      std::chrono::system_clock::now().time_since_epoch())
                      .count();
  std::string stamp;
  for (auto v = static_cast<unsigned long long>(ms); v > 0; v /= 36) {
    stamp.insert(stamp.begin(), "0123456789abcdefghijklmnopqrstuvwxyz"[v % 36]);
  }
  return fmt::format("op-{}-{}", stamp, next_serial_++);
}

OperationSnapshot OperationManager::Start(const StartOptions& options, Body body) {
  if (options.kind.empty()) {
    throw Error(ErrorCode::kInvalidArgument, "MISSING_KIND", "an operation needs a kind", "kind");
  }
  if (options.result_type == typeid(void)) {
    throw Error(ErrorCode::kInvalidArgument, "MISSING_RESULT_TYPE",
                fmt::format("operation kind '{}' needs a result type", options.kind));
  }
  std::shared_ptr<Entry> entry;
  {
    std::lock_guard lock(mutex_);
    if (shutting_down_) {
      throw Error(ErrorCode::kUnavailable, "SHUTTING_DOWN",
                  "the server is shutting down and starts no new operations");
    }
    for (const auto& device : options.devices) {
      if (const auto it = holds_.find(device); it != holds_.end()) {
        ThrowDeviceBusy(device, it->second);
      }
    }
    ReapFinishedThreads();
    entry = std::make_shared<Entry>();
    auto& s = entry->state;
    s.id = NewId();
    s.kind = options.kind;
    s.target = options.target;
    s.held_devices = options.devices;
    s.moves_robot = std::find(options.devices.begin(), options.devices.end(), kRobotDevice) !=
                    options.devices.end();
    s.lease_id = options.lease_id;
    s.detached = options.detached;
    s.result_type = options.result_type;
    s.stage = "queued";
    s.create_time = s.update_time = std::chrono::system_clock::now();
    s.version = 1;
    for (const auto& device : options.devices) holds_[device] = s.id;
    entries_[s.id] = entry;
    order_.push_back(s.id);
    // The thread is created under the lock so Shutdown() always sees it to join.
    entry->thread = std::thread([this, entry, body = std::move(body)]() mutable {
      Context context(*this, entry);
      std::optional<OperationError> error;
      std::any response;
      try {
        context.ReportProgress("running", 0.0);
        response = body(context);
        if (response.type() != entry->state.result_type) {
          throw Error(
              ErrorCode::kInternal, "RESULT_TYPE_MISMATCH",
              fmt::format("operation kind '{}' returned a {} instead of a {}", entry->state.kind,
                          response.type().name(), entry->state.result_type.name()));
        }
      } catch (...) {
        error = DescribeCurrentException();
        response.reset();
      }
      Finish(*entry, std::move(error), std::move(response));
    });
    spdlog::info("operation {} started: kind={} target='{}' devices=[{}]{}", s.name(), s.kind,
                 s.target, fmt::join(s.held_devices, ", "), s.detached ? " detached" : "");
    return s;
  }
}

void OperationManager::Finish(Entry& entry, std::optional<OperationError> error,
                              std::any response) {
  std::lock_guard lock(mutex_);
  auto& s = entry.state;
  s.done = true;
  s.end_time = s.update_time = std::chrono::system_clock::now();
  if (error) {
    s.error = std::move(error);
    s.stage = s.error->code == ErrorCode::kCancelled ? "cancelled" : "failed";
    spdlog::warn("operation {} ended with {}: {}", s.name(), s.error->reason, s.error->message);
  } else {
    s.response = std::make_shared<const std::any>(std::move(response));
    s.stage = "done";
    s.progress_percent = 100.0;
    spdlog::info("operation {} done", s.name());
  }
  ++s.version;
  for (const auto& device : s.held_devices) {
    if (const auto it = holds_.find(device); it != holds_.end() && it->second == s.id) {
      holds_.erase(it);
    }
  }
  entry.thread_finished = true;
  changed_.notify_all();
}

void OperationManager::ReapFinishedThreads() {
  for (auto& [id, entry] : entries_) {
    if (entry->thread_finished && entry->thread.joinable()) entry->thread.join();
  }
  // Forget the oldest finished operations beyond the retention limit.
  std::size_t finished = 0;
  for (const auto& id : order_) finished += entries_.at(id)->state.done ? 1 : 0;
  for (auto it = order_.begin(); it != order_.end() && finished > max_finished_;) {
    auto e = entries_.find(*it);
    if (e->second->state.done && !e->second->thread.joinable()) {
      entries_.erase(e);
      it = order_.erase(it);
      --finished;
    } else {
      ++it;
    }
  }
}

std::shared_ptr<OperationManager::Entry> OperationManager::Find(const std::string& id) const {
  auto it = entries_.find(id);
  if (it == entries_.end()) {
    throw Error(ErrorCode::kNotFound, "OPERATION_NOT_FOUND",
                fmt::format("operations/{} does not exist (finished operations are kept for "
                            "the last {} only)",
                            id, max_finished_),
                "name");
  }
  return it->second;
}

OperationSnapshot OperationManager::Get(const std::string& id) const {
  std::lock_guard lock(mutex_);
  return Find(id)->state;
}

std::vector<OperationSnapshot> OperationManager::List() const {
  std::lock_guard lock(mutex_);
  std::vector<OperationSnapshot> out;
  out.reserve(order_.size());
  for (auto it = order_.rbegin(); it != order_.rend(); ++it) out.push_back(entries_.at(*it)->state);
  return out;
}

OperationSnapshot OperationManager::Cancel(const std::string& id) {
  std::lock_guard lock(mutex_);
  auto entry = Find(id);
  auto& s = entry->state;
  if (!s.done && !s.cancel_requested) {
    s.cancel_requested = true;
    s.cancel_reason = "CANCELLED";
    s.update_time = std::chrono::system_clock::now();
    ++s.version;
    changed_.notify_all();
    spdlog::info("operation {} cancel requested", s.name());
  }
  return s;
}

OperationSnapshot OperationManager::WaitForChange(
    const std::string& id, std::uint64_t after_version,
    std::chrono::steady_clock::time_point deadline) const {
  std::unique_lock lock(mutex_);
  auto entry = Find(id);
  changed_.wait_until(lock, deadline, [&] {
    return entry->state.version > after_version || entry->state.done || shutting_down_;
  });
  return entry->state;
}

OperationSnapshot OperationManager::WaitDone(const std::string& id,
                                             std::chrono::steady_clock::time_point deadline) const {
  std::unique_lock lock(mutex_);
  auto entry = Find(id);
  changed_.wait_until(lock, deadline, [&] { return entry->state.done || shutting_down_; });
  return entry->state;
}

std::vector<std::string> OperationManager::Running() const {
  std::lock_guard lock(mutex_);
  std::vector<std::string> out;
  for (const auto& id : order_) {
    if (!entries_.at(id)->state.done) out.push_back(id);
  }
  return out;
}

std::string OperationManager::MotionOperation() const { return HolderOf(kRobotDevice); }

std::string OperationManager::HolderOf(const std::string& device) const {
  std::lock_guard lock(mutex_);
  const auto it = holds_.find(device);
  return it == holds_.end() ? std::string() : it->second;
}

std::map<std::string, std::string> OperationManager::DeviceHolds() const {
  std::lock_guard lock(mutex_);
  return holds_;
}

std::vector<std::string> OperationManager::CancelAttachedTo(const std::string& lease_id) {
  std::vector<std::string> cancelled;
  if (lease_id.empty()) return cancelled;
  std::lock_guard lock(mutex_);
  for (const auto& id : order_) {
    auto& s = entries_.at(id)->state;
    if (s.done || s.detached || s.lease_id != lease_id) continue;
    cancelled.push_back(id);
    if (s.cancel_requested) continue;
    s.cancel_requested = true;
    s.cancel_reason = "LEASE_ENDED";
    s.update_time = std::chrono::system_clock::now();
    ++s.version;
    spdlog::info("operation {} cancel requested: its control lease ended", s.name());
  }
  if (!cancelled.empty()) changed_.notify_all();
  return cancelled;
}

bool OperationManager::shutting_down() const {
  std::lock_guard lock(mutex_);
  return shutting_down_;
}

void OperationManager::Shutdown() {
  std::vector<std::thread> threads;
  {
    std::lock_guard lock(mutex_);
    shutting_down_ = true;
    for (auto& [id, entry] : entries_) {
      if (!entry->state.done && !entry->state.cancel_requested) {
        entry->state.cancel_requested = true;
        entry->state.cancel_reason = "SHUTTING_DOWN";
        ++entry->state.version;
      }
      if (entry->thread.joinable()) threads.push_back(std::move(entry->thread));
    }
    changed_.notify_all();
  }
  for (auto& t : threads) t.join();
}

}  // namespace cellsrv
