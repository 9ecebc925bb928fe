#pragma once

// LeaseKeeper: holds the cell's control lease (CellService.KeepControl) for as long as it lives.
//
// Acquire sends the first request with the client's name and waits for the grant (the lease id
// and the lease timeout). A thread of its own then sends a heartbeat every lease_timeout / 4 and
// reads each acknowledgement. Release (or the destructor) sends `release: true` and ends the
// stream, so the server ends the lease cleanly (it stops the robot and cancels what was started
// under the lease, as for any lease end). If the process dies the stream breaks and the server's
// deadman does the same.
//
// A command that needs the lease adds it with Attach (request metadata "cell-lease-id") and must
// keep the keeper alive until the command is over, e.g. while waiting for a move_to operation.
//
// Threading: Acquire, Release and the destructor are called from one thread; lease_id(),
// timeout(), Attach() and Lost() from any.

#include <chrono>
#include <condition_variable>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>

#include <grpcpp/grpcpp.h>

#include "cell/v1/cell_service.grpc.pb.h"

namespace cellctl {

/// Request metadata of commands that need the lease.
inline constexpr char kLeaseIdMetadata[] = "cell-lease-id";
/// Request metadata that starts a long operation detached from the lease ("true").
inline constexpr char kLeaseDetachMetadata[] = "cell-lease-detach";

/// Adds the lease metadata (and the detach flag when `detach`) to a command's context.
void AttachLease(grpc::ClientContext& context, const std::string& lease_id, bool detach);

class LeaseKeeper {
 public:
  /// Takes the lease for `client_name`. Returns nullptr with `status` set when the server
  /// refuses (FAILED_PRECONDITION LEASE_HELD naming the holder, INVALID_ARGUMENT for a bad
  /// name), cannot be reached (UNAVAILABLE), or does not grant within `grant_timeout`
  /// (DEADLINE_EXCEEDED).
  static std::unique_ptr<LeaseKeeper> Acquire(cell::v1::CellService::Stub& stub,
                                              const std::string& client_name,
                                              std::chrono::milliseconds grant_timeout,
                                              grpc::Status& status);
  /// Releases the lease if still held.
  ~LeaseKeeper();
  LeaseKeeper(const LeaseKeeper&) = delete;
  LeaseKeeper& operator=(const LeaseKeeper&) = delete;

  const std::string& lease_id() const { return lease_id_; }
  /// The server's lease timeout; heartbeats go out every quarter of it.
  std::chrono::milliseconds timeout() const { return timeout_; }
  /// Heartbeats the server acknowledged so far.
  std::uint64_t heartbeats() const;

  void Attach(grpc::ClientContext& context, bool detach = false) const {
    AttachLease(context, lease_id_, detach);
  }

  /// Why the lease was lost before Release (e.g. FAILED_PRECONDITION LEASE_EXPIRED when
  /// heartbeats came too late, UNAVAILABLE when the server went away); nullopt while held.
  std::optional<grpc::Status> Lost() const;

  /// Ends the lease (`release: true`) and the stream. Returns OK, or the status that had ended
  /// the lease before (as Lost()). Idempotent.
  grpc::Status Release();

 private:
  explicit LeaseKeeper(cell::v1::CellService::Stub& stub);
  // The stream's thread: grant, heartbeats, release.
  void Run(std::string client_name);
  // Records the end of the stream; requires mutex_ unlocked.
  void EndStream(const grpc::Status& status);

  grpc::ClientContext context_;
  std::unique_ptr<
      grpc::ClientReaderWriter<cell::v1::KeepControlRequest, cell::v1::KeepControlResponse>>
      stream_;
  std::string lease_id_;
  std::chrono::milliseconds timeout_{0};

  mutable std::mutex mutex_;
  std::condition_variable changed_;
  bool granted_ = false;
  bool release_requested_ = false;
  bool ended_ = false;  // the stream is over (released, refused or broken)
  std::uint64_t heartbeats_ = 0;
  std::optional<grpc::Status> lost_;  // set when the stream ended without a release
  std::thread thread_;
};

}  // namespace cellctl
