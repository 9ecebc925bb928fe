#include "lease_keeper.h"

#include <google/protobuf/util/time_util.h>

namespace cellctl {

using google::protobuf::util::TimeUtil;

void AttachLease(grpc::ClientContext& context, const std::string& lease_id, bool detach) {
  if (!lease_id.empty()) context.AddMetadata(kLeaseIdMetadata, lease_id);
  if (detach) context.AddMetadata(kLeaseDetachMetadata, "true");
}

LeaseKeeper::LeaseKeeper(cell::v1::CellService::Stub& stub)
    : stream_(stub.KeepControl(&context_)) {}

std::unique_ptr<LeaseKeeper> LeaseKeeper::Acquire(cell::v1::CellService::Stub& stub,
                                                  const std::string& client_name,
                                                  std::chrono::milliseconds grant_timeout,
                                                  grpc::Status& status) {
  std::unique_ptr<LeaseKeeper> keeper(new LeaseKeeper(stub));
  keeper->thread_ = std::thread(&LeaseKeeper::Run, keeper.get(), client_name);
  std::unique_lock lock(keeper->mutex_);
  const bool answered = keeper->changed_.wait_for(
      lock, grant_timeout, [&] { return keeper->granted_ || keeper->ended_; });
  if (keeper->granted_) {
    status = grpc::Status::OK;
    return keeper;
  }
  lock.unlock();
  if (!answered) keeper->context_.TryCancel();
  keeper->thread_.join();
  status = answered ? keeper->lost_.value_or(
                          grpc::Status(grpc::StatusCode::UNKNOWN, "the control lease stream ended"))
                    : grpc::Status(grpc::StatusCode::DEADLINE_EXCEEDED,
                                   "the server did not grant the control lease within " +
                                       std::to_string(grant_timeout.count()) + " ms");
  keeper->ended_ = true;  // the destructor has nothing left to do
  return nullptr;
}

LeaseKeeper::~LeaseKeeper() { (void)Release(); }

std::uint64_t LeaseKeeper::heartbeats() const {
  std::lock_guard lock(mutex_);
  return heartbeats_;
}

std::optional<grpc::Status> LeaseKeeper::Lost() const {
  std::lock_guard lock(mutex_);
  return lost_;
}

grpc::Status LeaseKeeper::Release() {
  {
    std::lock_guard lock(mutex_);
    release_requested_ = true;
  }
  changed_.notify_all();
  if (thread_.joinable()) thread_.join();
  std::lock_guard lock(mutex_);
  return lost_.value_or(grpc::Status::OK);
}

void LeaseKeeper::EndStream(const grpc::Status& status) {
  {
    std::lock_guard lock(mutex_);
    ended_ = true;
    if (!release_requested_ || !status.ok()) {
      lost_ = status.ok() ? grpc::Status(grpc::StatusCode::UNAVAILABLE,
                                         "the server ended the control lease stream")
                          : status;
    }
  }
  changed_.notify_all();
}

void LeaseKeeper::Run(std::string client_name) {
  cell::v1::KeepControlRequest request;
  request.set_client_name(std::move(client_name));
  cell::v1::KeepControlResponse response;
  if (!stream_->Write(request) || !stream_->Read(&response)) {
    EndStream(stream_->Finish());  // refused (LEASE_HELD ...) or unreachable
    return;
  }
  lease_id_ = response.lease_id();
  timeout_ = std::chrono::milliseconds(TimeUtil::DurationToMilliseconds(response.lease_timeout()));
  // The server's deadman fires after `timeout_` without a heartbeat; a quarter of it leaves room
  // for a slow scheduler. 1 ms at least, should a server ever send a zero timeout.
  const auto period = std::max(std::chrono::milliseconds(1), timeout_ / 4);
  {
    std::lock_guard lock(mutex_);
    granted_ = true;
  }
  changed_.notify_all();

  while (true) {
    {
      std::unique_lock lock(mutex_);
      if (changed_.wait_for(lock, period, [&] { return release_requested_; })) break;
    }
    cell::v1::KeepControlRequest heartbeat;
    if (!stream_->Write(heartbeat) || !stream_->Read(&response)) {
      EndStream(stream_->Finish());  // LEASE_EXPIRED, server gone, shutting down
      return;
    }
    std::lock_guard lock(mutex_);
    heartbeats_ = response.heartbeats();
  }
  cell::v1::KeepControlRequest release;
  release.set_release(true);
  (void)stream_->Write(release);
  (void)stream_->WritesDone();
  EndStream(stream_->Finish());
}

}  // namespace cellctl
