#pragma once

// The server core's error vocabulary. Procedures throw `Error`; server/api turns it into a gRPC
// status with one google.rpc.ErrorInfo. Storage and driver errors have types of their own and are
// mapped in the same place.

#include <stdexcept>
#include <string>

namespace cellsrv {

/// The kinds of failure a client can tell apart (a subset of the gRPC codes, same meaning).
enum class ErrorCode {
  kInvalidArgument,     ///< The request is malformed; retrying it unchanged fails again.
  kNotFound,            ///< A named resource does not exist.
  kAlreadyExists,       ///< The resource to create exists already.
  kFailedPrecondition,  ///< The cell is not in a state that allows this (e.g. unreachable pose).
  kAborted,             ///< A conflicting operation holds the resource (e.g. robot motion).
  kCancelled,           ///< The work was cancelled on request.
  kDeadlineExceeded,    ///< The work did not finish in the time allowed.
  kUnavailable,         ///< The server is shutting down or a device is unreachable; retry later.
  kResourceExhausted,   ///< A limit was reached (e.g. too many operations).
  kInternal,            ///< A bug or an unexpected failure.
};

/// An error with a machine-readable UPPER_SNAKE `reason` and, for bad input, the request field.
class Error : public std::runtime_error {
 public:
  Error(ErrorCode code, std::string reason, const std::string& message, std::string field = {})
      : std::runtime_error(message),
        code_(code),
        reason_(std::move(reason)),
        field_(std::move(field)) {}

  ErrorCode code() const { return code_; }
  const std::string& reason() const { return reason_; }
  /// The offending request field (AIP-193 style path such as `name` or `poses[3]`), or empty.
  const std::string& field() const { return field_; }

 private:
  ErrorCode code_;
  std::string reason_;
  std::string field_;
};

}  // namespace cellsrv
