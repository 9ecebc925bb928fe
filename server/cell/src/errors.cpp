#include "cellsrv/cell/errors.h"

#include <fmt/format.h>

#include "cellsrv/drivers/errors.h"
#include "cellsrv/storage/errors.h"

namespace cellsrv {

namespace {

ErrorCode CodeOf(DriverErrorReason reason) {
  switch (reason) {
    case DriverErrorReason::kInvalidArgument:
      return ErrorCode::kInvalidArgument;
    case DriverErrorReason::kLinkLost:
      return ErrorCode::kUnavailable;
    case DriverErrorReason::kRobotMoving:
      return ErrorCode::kAborted;
    case DriverErrorReason::kConfiguration:
      return ErrorCode::kInternal;
    case DriverErrorReason::kNotConfigured:
    case DriverErrorReason::kNotActive:
    case DriverErrorReason::kInvalidTransition:
    case DriverErrorReason::kProtectiveStop:
    case DriverErrorReason::kEmergencyStop:
    case DriverErrorReason::kOutOfReach:
    case DriverErrorReason::kJointLimit:
    case DriverErrorReason::kSingular:
      return ErrorCode::kFailedPrecondition;
  }
  return ErrorCode::kInternal;
}

}  // namespace

OperationError DescribeCurrentException() {
  try {
    throw;
  } catch (const Error& e) {
    return {e.code(), e.reason(), e.what(), e.field()};
  } catch (const DriverError& e) {
    return {CodeOf(e.reason()), std::string(ReasonName(e.reason())), e.what(),
            e.joint_index() >= 0 ? fmt::format("joints[{}]", e.joint_index()) : ""};
  } catch (const storage::InvalidArgumentError& e) {
    return {ErrorCode::kInvalidArgument, "INVALID_ARGUMENT", e.what(), e.field()};
  } catch (const storage::NotFoundError& e) {
    return {ErrorCode::kNotFound, "NOT_FOUND", e.what(), ""};
  } catch (const storage::AlreadyExistsError& e) {
    return {ErrorCode::kAlreadyExists, "ALREADY_EXISTS", e.what(), ""};
  } catch (const storage::FailedPreconditionError& e) {
    return {ErrorCode::kFailedPrecondition, "FAILED_PRECONDITION", e.what(), ""};
  } catch (const storage::CancelledError& e) {
    return {ErrorCode::kCancelled, "CANCELLED", e.what(), ""};
  } catch (const storage::DatabaseError& e) {
    if (e.busy()) return {ErrorCode::kUnavailable, "DATABASE_BUSY", e.what(), ""};
    return {ErrorCode::kInternal, "DATABASE_ERROR", e.what(), ""};
  } catch (const std::exception& e) {
    return {ErrorCode::kInternal, "INTERNAL", fmt::format("internal error: {}", e.what()), ""};
  } catch (...) {
    return {ErrorCode::kInternal, "INTERNAL", "internal error: unknown exception", ""};
  }
}

}  // namespace cellsrv
