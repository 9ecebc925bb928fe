#pragma once

// The one place where exceptions become gRPC statuses. Every handler runs inside Handle(), so
// no handler repeats try/catch (STYLE.md, after viam-cpp-sdk's make_service_helper).

#include <chrono>
#include <condition_variable>
#include <exception>
#include <memory>
#include <mutex>
#include <string>
#include <utility>

#include <grpcpp/grpcpp.h>

#include "cellsrv/drivers/errors.h"
#include "server/cell/errors.h"

namespace cellsrv::api {

inline constexpr char kErrorDomain[] = "cell.v1";

/// A status carrying a google.rpc.Status with one google.rpc.ErrorInfo (reason, domain, and the
/// field in metadata when given) in the grpc-status-details-bin trailer.
grpc::Status MakeStatus(grpc::StatusCode code, const std::string& reason,
                        const std::string& message, const std::string& field = {});

grpc::StatusCode ToGrpcCode(ErrorCode code);
/// Refusals of a robot that is not ready or a target it cannot reach are FAILED_PRECONDITION;
/// malformed requests INVALID_ARGUMENT; a lost link UNAVAILABLE; "robot moving" ABORTED.
grpc::StatusCode ToGrpcCode(DriverErrorReason reason);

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
