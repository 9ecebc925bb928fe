#include "cellsrv/api/status.h"

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "cellsrv/storage/resources.h"
#include "google/rpc/error_details.pb.h"

namespace cellsrv::api {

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

google::rpc::Status ToRpcStatus(const OperationError& error) {
  google::rpc::ErrorInfo info;
  info.set_reason(error.reason);
  info.set_domain(kErrorDomain);
  if (!error.field.empty()) (*info.mutable_metadata())["field"] = error.field;
  google::rpc::Status status;
  status.set_code(static_cast<int>(ToGrpcCode(error.code)));
  status.set_message(error.message);
  status.add_details()->PackFrom(info);
  return status;
}

grpc::Status ToStatus(const OperationError& error) {
  return grpc::Status(ToGrpcCode(error.code), error.message,
                      ToRpcStatus(error).SerializeAsString());
}

grpc::Status CurrentExceptionToStatus(const char* method) {
  const OperationError error = DescribeCurrentException();
  if (error.code == ErrorCode::kInternal) spdlog::error("{}: {}", method, error.message);
  return ToStatus(error);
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
  std::string id = value.substr(prefix.size());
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
