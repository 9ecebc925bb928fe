#include "server/api/status.h"

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "cellsrv/drivers/errors.h"
#include "cellsrv/storage/errors.h"
#include "cellsrv/storage/resources.h"
#include "google/rpc/error_details.pb.h"
#include "google/rpc/status.pb.h"

namespace cellsrv::api {

grpc::Status MakeStatus(grpc::StatusCode code, const std::string& reason,
                        const std::string& message, const std::string& field) {
  google::rpc::ErrorInfo info;
  info.set_reason(reason);
  info.set_domain(kErrorDomain);
  if (!field.empty()) (*info.mutable_metadata())["field"] = field;
  google::rpc::Status status;
  status.set_code(static_cast<int>(code));
  status.set_message(message);
  status.add_details()->PackFrom(info);
  return grpc::Status(code, message, status.SerializeAsString());
}

grpc::StatusCode ToGrpcCode(ErrorCode code) {
  switch (code) {
    case ErrorCode::kInvalidArgument:
      return grpc::StatusCode::INVALID_ARGUMENT;
    case ErrorCode::kNotFound:
      return grpc::StatusCode::NOT_FOUND;
    case ErrorCode::kAlreadyExists:
      return grpc::StatusCode::ALREADY_EXISTS;
    case ErrorCode::kFailedPrecondition:
      return grpc::StatusCode::FAILED_PRECONDITION;
    case ErrorCode::kAborted:
      return grpc::StatusCode::ABORTED;
    case ErrorCode::kCancelled:
      return grpc::StatusCode::CANCELLED;
    case ErrorCode::kDeadlineExceeded:
      return grpc::StatusCode::DEADLINE_EXCEEDED;
    case ErrorCode::kUnavailable:
      return grpc::StatusCode::UNAVAILABLE;
    case ErrorCode::kResourceExhausted:
      return grpc::StatusCode::RESOURCE_EXHAUSTED;
    case ErrorCode::kInternal:
      return grpc::StatusCode::INTERNAL;
  }
  return grpc::StatusCode::INTERNAL;
}

grpc::StatusCode ToGrpcCode(DriverErrorReason reason) {
  switch (reason) {
    case DriverErrorReason::kInvalidArgument:
      return grpc::StatusCode::INVALID_ARGUMENT;
    case DriverErrorReason::kLinkLost:
      return grpc::StatusCode::UNAVAILABLE;
    case DriverErrorReason::kRobotMoving:
      return grpc::StatusCode::ABORTED;
    case DriverErrorReason::kConfiguration:
      return grpc::StatusCode::INTERNAL;
    case DriverErrorReason::kNotConfigured:
    case DriverErrorReason::kNotActive:
    case DriverErrorReason::kInvalidTransition:
    case DriverErrorReason::kProtectiveStop:
    case DriverErrorReason::kEmergencyStop:
    case DriverErrorReason::kOutOfReach:
    case DriverErrorReason::kJointLimit:
    case DriverErrorReason::kSingular:
      return grpc::StatusCode::FAILED_PRECONDITION;
  }
  return grpc::StatusCode::INTERNAL;
}

grpc::Status CurrentExceptionToStatus(const char* method) {
  try {
    throw;
  } catch (const Error& e) {
    if (e.code() == ErrorCode::kInternal) spdlog::error("{}: {}", method, e.what());
    return MakeStatus(ToGrpcCode(e.code()), e.reason(), e.what(), e.field());
  } catch (const DriverError& e) {
    return MakeStatus(ToGrpcCode(e.reason()), std::string(ReasonName(e.reason())), e.what(),
                      e.joint_index() >= 0 ? fmt::format("joints[{}]", e.joint_index()) : "");
  } catch (const storage::InvalidArgumentError& e) {
    return MakeStatus(grpc::StatusCode::INVALID_ARGUMENT, "INVALID_ARGUMENT", e.what(), e.field());
  } catch (const storage::NotFoundError& e) {
    return MakeStatus(grpc::StatusCode::NOT_FOUND, "NOT_FOUND", e.what());
  } catch (const storage::AlreadyExistsError& e) {
    return MakeStatus(grpc::StatusCode::ALREADY_EXISTS, "ALREADY_EXISTS", e.what());
  } catch (const storage::FailedPreconditionError& e) {
    return MakeStatus(grpc::StatusCode::FAILED_PRECONDITION, "FAILED_PRECONDITION", e.what());
  } catch (const storage::CancelledError& e) {
    return MakeStatus(grpc::StatusCode::CANCELLED, "CANCELLED", e.what());
  } catch (const storage::DatabaseError& e) {
    if (e.busy()) return MakeStatus(grpc::StatusCode::UNAVAILABLE, "DATABASE_BUSY", e.what());
    spdlog::error("{}: database error: {}", method, e.what());
    return MakeStatus(grpc::StatusCode::INTERNAL, "DATABASE_ERROR", e.what());
  } catch (const std::exception& e) {
    spdlog::error("{}: internal error: {}", method, e.what());
    return MakeStatus(grpc::StatusCode::INTERNAL, "INTERNAL",
                      fmt::format("internal error: {}", e.what()));
  } catch (...) {
    spdlog::error("{}: unknown exception", method);
    return MakeStatus(grpc::StatusCode::INTERNAL, "INTERNAL", "internal error");
  }
}

std::unique_ptr<CallGate::Ticket> CallGate::Admit() {
  std::lock_guard lock(mutex_);
  if (closed_) {
    throw Error(ErrorCode::kUnavailable, "SHUTTING_DOWN",
                "the server is shutting down and takes no new calls");
  }
  ++in_flight_;
  return std::make_unique<Ticket>(*this);
}

void CallGate::Leave() {
  std::lock_guard lock(mutex_);
  if (--in_flight_ == 0) idle_.notify_all();
}

void CallGate::Close() {
  std::lock_guard lock(mutex_);
  closed_ = true;
}

bool CallGate::WaitIdle(std::chrono::steady_clock::time_point deadline) {
  std::unique_lock lock(mutex_);
  return idle_.wait_until(lock, deadline, [&] { return in_flight_ == 0; });
}

void ThrowRequired(const std::string& field) {
  throw Error(ErrorCode::kInvalidArgument, "REQUIRED_FIELD_MISSING",
              fmt::format("{} is required", field), field);
}

std::string ParseResourceName(const std::string& value, const std::string& collection,
                              const std::string& field) {
  if (value.empty()) ThrowRequired(field);
  const std::string prefix = collection + "/";
  if (value.rfind(prefix, 0) != 0 || value.size() == prefix.size()) {
    throw Error(ErrorCode::kInvalidArgument, "INVALID_RESOURCE_NAME",
                fmt::format("{} must look like '{}/{{id}}', got '{}'", field, collection, value),
                field);
  }
  const std::string id = value.substr(prefix.size());
  if (!storage::IsValidResourceId(id)) {
    throw Error(ErrorCode::kInvalidArgument, "INVALID_RESOURCE_NAME",
                fmt::format("{} '{}' is malformed: the id after '{}' must match "
                            "[a-z][a-z0-9-]{{0,62}}",
                            field, value, prefix),
                field);
  }
  return id;
}

}  // namespace cellsrv::api
