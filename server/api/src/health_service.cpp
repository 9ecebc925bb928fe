#include "cellsrv/api/health_service.h"

#include <chrono>

#include <spdlog/spdlog.h>

namespace cellsrv::api {

namespace {
using grpc::health::v1::HealthCheckResponse;
// How often a Watch wakes to notice that its client went away.
constexpr auto kPollClient = std::chrono::milliseconds(100);
}  // namespace

HealthServiceImpl::HealthServiceImpl(std::set<std::string> services)
    : services_(std::move(services)) {}

HealthServiceImpl::ServingStatus HealthServiceImpl::StatusOf(const std::string& service) const {
  if (!service.empty() && services_.count(service) == 0) {
    return HealthCheckResponse::SERVICE_UNKNOWN;
  }
  return serving_ && !shut_down_ ? HealthCheckResponse::SERVING : HealthCheckResponse::NOT_SERVING;
}

void HealthServiceImpl::SetServing(bool serving) {
  std::lock_guard lock(mutex_);
  if (shut_down_ || serving_ == serving) return;
  serving_ = serving;
  ++version_;
  changed_.notify_all();
}

void HealthServiceImpl::Shutdown() {
  std::lock_guard lock(mutex_);
  if (shut_down_) return;
  shut_down_ = true;
  ++version_;
  changed_.notify_all();
}

grpc::Status HealthServiceImpl::Check(grpc::ServerContext*,
                                      const grpc::health::v1::HealthCheckRequest* request,
                                      HealthCheckResponse* response) {
  std::lock_guard lock(mutex_);
  const auto status = StatusOf(request->service());
  if (status == HealthCheckResponse::SERVICE_UNKNOWN) {
    return grpc::Status(grpc::StatusCode::NOT_FOUND,
                        "unknown service '" + request->service() + "'");
  }
  response->set_status(status);
  return grpc::Status::OK;
}

grpc::Status HealthServiceImpl::Watch(grpc::ServerContext* context,
                                      const grpc::health::v1::HealthCheckRequest* request,
                                      grpc::ServerWriter<HealthCheckResponse>* writer) {
  std::unique_lock lock(mutex_);
  std::uint64_t sent_version = 0;
  bool first = true;
  while (!context->IsCancelled()) {
    if (first || version_ != sent_version) {
      HealthCheckResponse response;
      response.set_status(StatusOf(request->service()));
      const bool ended = shut_down_;
      sent_version = version_;
      first = false;
      lock.unlock();
      if (!writer->Write(response)) return grpc::Status::OK;  // the client went away
      if (ended) {
        spdlog::debug("health watch of '{}' ended: the server is shutting down",
                      request->service());
        return grpc::Status::OK;
      }
      lock.lock();
    }
    changed_.wait_for(lock, kPollClient, [&] { return version_ != sent_version; });
  }
  return grpc::Status::OK;
}

}  // namespace cellsrv::api
