#pragma once

// The server core's error vocabulary. Procedures throw `Error`; storage and driver errors have
// types of their own. DescribeCurrentException() turns any of them into one OperationError, the
// single description that server/api turns into a gRPC status (a call that fails at once) or
// into an Operation's error (work that fails later): the same code, reason and field either way.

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

/// What went wrong, as a client sees it: the code, an UPPER_SNAKE reason (e.g. "CANCELLED",
/// "OUT_OF_REACH"), a message for people, and the offending request field (or empty).
struct OperationError {
  ErrorCode code = ErrorCode::kInternal;
  std::string reason;
  std::string message;
  std::string field;
};

/// Describes the exception in flight; call it inside a catch block. Error keeps its code,
/// reason and field; DriverError maps by its reason (refusals are kFailedPrecondition, a lost
/// link kUnavailable, a moving robot kAborted, a malformed request kInvalidArgument, with
/// `joints[i]` as the field for a joint); storage errors by their type; anything else is
/// kInternal (reason INTERNAL).
OperationError DescribeCurrentException();

}  // namespace cellsrv
