#include "server/cell/operations.h"

#include <algorithm>
#include <exception>
#include <utility>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

namespace cellsrv {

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
  std::shared_ptr<Entry> entry;
  {
    std::lock_guard lock(mutex_);
    if (shutting_down_) {
      throw Error(ErrorCode::kUnavailable, "SHUTTING_DOWN",
                  "the server is shutting down and starts no new operations");
    }
    if (options.moves_robot && !motion_id_.empty()) {
      throw Error(
          ErrorCode::kAborted, "ROBOT_BUSY",
          fmt::format("operations/{} moves the robot; one motion operation at a time", motion_id_));
    }
    ReapFinishedThreads();
    entry = std::make_shared<Entry>();
    auto& s = entry->state;
    s.id = NewId();
    s.kind = options.kind;
    s.target = options.target;
    s.moves_robot = options.moves_robot;
    s.stage = "queued";
    s.create_time = s.update_time = std::chrono::system_clock::now();
    s.version = 1;
    if (options.moves_robot) motion_id_ = s.id;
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
      } catch (const Error& e) {
        error = OperationError{e.code(), e.reason(), e.what()};
      } catch (const std::exception& e) {
        error = OperationError{ErrorCode::kInternal, "INTERNAL", e.what()};
      } catch (...) {
        error = OperationError{ErrorCode::kInternal, "INTERNAL", "unknown exception"};
      }
      Finish(*entry, std::move(error), std::move(response));
    });
    spdlog::info("operation {} started: kind={} target='{}' moves_robot={}", s.name(), s.kind,
                 s.target, s.moves_robot);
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
    s.response = std::move(response);
    s.stage = "done";
    s.progress_percent = 100.0;
    spdlog::info("operation {} done", s.name());
  }
  ++s.version;
  if (motion_id_ == s.id) motion_id_.clear();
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

std::string OperationManager::MotionOperation() const {
  std::lock_guard lock(mutex_);
  return motion_id_;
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
        ++entry->state.version;
      }
      if (entry->thread.joinable()) threads.push_back(std::move(entry->thread));
    }
    changed_.notify_all();
  }
  for (auto& t : threads) t.join();
}

}  // namespace cellsrv
