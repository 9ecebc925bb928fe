#pragma once

// The one place where failures become gRPC statuses. Every handler runs inside Handle(), so no
// handler repeats try/catch (after viam-cpp-sdk's make_service_helper). A call that fails at once
// and an operation that fails later describe their failure the same way (OperationError, from
// DescribeCurrentException in the core) and get the same google.rpc.Status from ToRpcStatus.

#include <chrono>
#include <condition_variable>
#include <exception>
#include <memory>
#include <mutex>
#include <string>
#include <utility>

#include <grpcpp/grpcpp.h>

#include "cellsrv/cell/errors.h"
#include "google/rpc/status.pb.h"

namespace cellsrv::api {

inline constexpr char kErrorDomain[] = "cell.v1";

grpc::StatusCode ToGrpcCode(ErrorCode code);

/// The google.rpc.Status of a failure: its code, message and one google.rpc.ErrorInfo (domain
/// "cell.v1", the reason, and the field in metadata["field"] when there is one). An Operation's
/// `error` is exactly this.
google::rpc::Status ToRpcStatus(const OperationError& error);
/// The same as a gRPC status, the google.rpc.Status in the grpc-status-details-bin trailer.
grpc::Status ToStatus(const OperationError& error);

/// Converts the exception in flight (call inside a catch block) into a status, logging internal
/// errors with the method name.
grpc::Status CurrentExceptionToStatus(const char* method);

/// Admits calls while the server serves and counts those in flight, so that shutdown can
/// refuse new calls and wait for the running ones itself (gRPC's own Shutdown deadline also
/// waits for clients to close their connections, which they need not do).
/// Thread-safe.
class CallGate {
 public:
  /// Counts one call in flight for its lifetime.
  class Ticket {
   public:
    explicit Ticket(CallGate& gate) : gate_(gate) {}
    ~Ticket() { gate_.Leave(); }
    Ticket(const Ticket&) = delete;
    Ticket& operator=(const Ticket&) = delete;

   private:
    CallGate& gate_;
  };

  /// Admits a call; throws Error kUnavailable (SHUTTING_DOWN) once Close() was called.
  [[nodiscard]] std::unique_ptr<Ticket> Admit();
  /// Refuses every call from now on.
  void Close();
  /// Waits until no admitted call is in flight or the deadline passes; true if none is.
  bool WaitIdle(std::chrono::steady_clock::time_point deadline);

 private:
  void Leave();

  std::mutex mutex_;
  std::condition_variable idle_;
  int in_flight_ = 0;
  bool closed_ = false;
};

/// Admits the call through `gate`, runs `fn` (returning void) and turns any exception into a
/// status.
template <typename F>
grpc::Status Handle(const char* method, CallGate& gate, F&& fn) {
  try {
    const auto ticket = gate.Admit();
    std::forward<F>(fn)();
    return grpc::Status::OK;
  } catch (...) {
    return CurrentExceptionToStatus(method);
  }
}

/// Throws Error kInvalidArgument (reason REQUIRED_FIELD_MISSING) naming `field`.
[[noreturn]] void ThrowRequired(const std::string& field);

/// Parses "{collection}/{id}" (e.g. "operations/op-1") and returns the id. Throws Error
/// kInvalidArgument naming `field`: REQUIRED_FIELD_MISSING when empty, INVALID_RESOURCE_NAME when
/// malformed.
std::string ParseResourceName(const std::string& value, const std::string& collection,
                              const std::string& field);

}  // namespace cellsrv::api
