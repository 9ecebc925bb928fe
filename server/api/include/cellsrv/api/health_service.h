#pragma once

// The standard grpc.health.v1.Health service, implemented here rather than with gRPC's default
// one so that shutdown is clean: Shutdown() sends NOT_SERVING to every Watch stream and then
// ends them, so a watching load balancer learns of the stop and the server need not wait out
// the drain time for streams that would otherwise never end.

#include <condition_variable>
#include <mutex>
#include <set>
#include <string>

#include "grpc/health/v1/health.grpc.pb.h"

namespace cellsrv::api {

class HealthServiceImpl final : public grpc::health::v1::Health::Service {
 public:
  /// `services`: the fully qualified service names that can be asked for besides "" (the
  /// server as a whole). Everything starts NOT_SERVING.
  explicit HealthServiceImpl(std::set<std::string> services);

  /// Sets every service SERVING or NOT_SERVING and tells the watchers.
  void SetServing(bool serving);
  /// NOT_SERVING for good: watchers get it, then their streams end. Idempotent.
  void Shutdown();

  grpc::Status Check(grpc::ServerContext* context,
                     const grpc::health::v1::HealthCheckRequest* request,
                     grpc::health::v1::HealthCheckResponse* response) override;
  grpc::Status Watch(grpc::ServerContext* context,
                     const grpc::health::v1::HealthCheckRequest* request,
                     grpc::ServerWriter<grpc::health::v1::HealthCheckResponse>* writer) override;

 private:
  using ServingStatus = grpc::health::v1::HealthCheckResponse::ServingStatus;
  ServingStatus StatusOf(const std::string& service) const;  // requires mutex_

  const std::set<std::string> services_;
  mutable std::mutex mutex_;
  std::condition_variable changed_;
  bool serving_ = false;
  bool shut_down_ = false;
  std::uint64_t version_ = 0;
};

}  // namespace cellsrv::api
