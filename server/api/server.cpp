#include "server/api/server.h"

#include <fmt/format.h>
#include <grpcpp/ext/proto_server_reflection_plugin.h>
#include <spdlog/spdlog.h>

#include "server/api/health_service.h"
#include "server/api/services.h"

namespace cellsrv::api {

ApiServer::ApiServer(Cell& cell, const std::string& listen_address)
    : cell_(cell),
      cell_service_(std::make_unique<CellServiceImpl>(cell, gate_)),
      operations_service_(std::make_unique<OperationsServiceImpl>(cell, gate_)),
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
    sim_service_ = std::make_unique<SimServiceImpl>(*mock, gate_);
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
  const auto deadline = std::chrono::steady_clock::now() + drain;
  // New calls are refused from here on; health watchers learn NOT_SERVING and their streams end.
  gate_.Close();
  health_service_->Shutdown();
  // Operations first: a running operation winds down (the robot stops) and the streams that
  // follow it end.
  cell_.Shutdown();
  if (!gate_.WaitIdle(deadline)) {
    spdlog::warn("calls still in flight after the {} ms drain; cancelling them", drain.count());
  }
  // Whatever is left is cancelled; connections are closed without waiting for the clients.
  server_->Shutdown(std::chrono::system_clock::now() + std::chrono::milliseconds(100));
  server_->Wait();
}

void ApiServer::Wait() { server_->Wait(); }

}  // namespace cellsrv::api
