#include "server/api/server.h"

#include <fmt/format.h>
#include <grpcpp/ext/proto_server_reflection_plugin.h>
#include <spdlog/spdlog.h>

#include "server/api/health_service.h"
#include "server/api/services.h"

namespace cellsrv::api {

ApiServer::ApiServer(Cell& cell, const std::string& listen_address)
    : cell_(cell),
      cell_service_(std::make_unique<CellServiceImpl>(cell)),
      operations_service_(std::make_unique<OperationsServiceImpl>(cell)),
      health_service_(std::make_unique<HealthServiceImpl>(
          std::set<std::string>{cell::v1::CellService::service_full_name(),
                                cell::v1::OperationsService::service_full_name()})) {
  grpc::EnableDefaultHealthCheckService(false);
  grpc::reflection::InitProtoReflectionServerBuilderPlugin();
  grpc::ServerBuilder builder;
  int port = 0;
  builder.AddListeningPort(listen_address, grpc::InsecureServerCredentials(), &port);
  builder.RegisterService(cell_service_.get());
  builder.RegisterService(operations_service_.get());
  builder.RegisterService(health_service_.get());
  if (sim::MockCell* mock = cell.hardware().mock_cell()) {
    sim_service_ = std::make_unique<SimServiceImpl>(cell, *mock);
    builder.RegisterService(sim_service_.get());
  }
  server_ = builder.BuildAndStart();
  if (!server_ || port == 0) {
    throw Error(
        ErrorCode::kUnavailable, "LISTEN_FAILED",
        fmt::format("cannot listen on '{}' (in use, or not a local address?)", listen_address),
        "listen_address");
  }
  const auto colon = listen_address.rfind(':');
  address_ = fmt::format("{}:{}", listen_address.substr(0, colon), port);
  health_service_->SetServing(true);
}

ApiServer::~ApiServer() { Shutdown(std::chrono::milliseconds(0)); }

std::shared_ptr<grpc::Channel> ApiServer::InProcessChannel() {
  return server_->InProcessChannel(grpc::ChannelArguments());
}

void ApiServer::Shutdown(std::chrono::milliseconds drain) {
  if (shut_down_) return;
  shut_down_ = true;
  // Watchers learn NOT_SERVING and their streams end, so they do not hold up the drain.
  health_service_->Shutdown();
  // Operations first: a running operation winds down (the robot stops) before its watchers go.
  cell_.Shutdown();
  server_->Shutdown(std::chrono::system_clock::now() + drain);
  server_->Wait();
}

void ApiServer::Wait() { server_->Wait(); }

}  // namespace cellsrv::api
