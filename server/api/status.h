#pragma once

// The one place where exceptions become gRPC statuses. Every handler runs inside Handle(), so
// no handler repeats try/catch (STYLE.md, after viam-cpp-sdk's make_service_helper).

#include <exception>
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

/// Runs `fn` (returning void) and turns any exception into a status.
template <typename F>
grpc::Status Handle(const char* method, F&& fn) {
  try {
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
