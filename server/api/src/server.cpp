#include "cellsrv/api/server.h"

#include <fmt/format.h>
#include <grpcpp/ext/proto_server_reflection_plugin.h>
#include <spdlog/spdlog.h>

#include "cellsrv/api/calibration_service.h"
#include "cellsrv/api/cell_service.h"
#include "cellsrv/api/execution_service.h"
#include "cellsrv/api/health_service.h"
#include "cellsrv/api/localisation_service.h"
#include "cellsrv/api/operations_service.h"
#include "cellsrv/api/robot_service.h"
#include "cellsrv/api/sensor_service.h"
#include "cellsrv/api/teaching_service.h"

namespace cellsrv::api {

OperationResults ApiServer::StandardResults() {
  OperationResults results;
  CellServiceImpl::RegisterResults(results);
  RobotServiceImpl::RegisterResults(results);
  SensorServiceImpl::RegisterResults(results);
  CalibrationServiceImpl::RegisterResults(results);
  TeachingServiceImpl::RegisterResults(results);
  LocalisationServiceImpl::RegisterResults(results);
  ExecutionServiceImpl::RegisterResults(results);
  return results;
}

ApiServer::ApiServer(Cell& cell, const std::string& listen_address,
                     const std::vector<ServiceFactory>& extra_services)
    : cell_(cell), results_(StandardResults()) {
  // A result without a wire form fails here, at start-up, not in a client's call.
  results_.CheckCovers(Cell::OperationKinds());
  const ServiceContext context{cell, gate_, results_};
  cell_service_ = std::make_unique<CellServiceImpl>(context);
  robot_service_ = std::make_unique<RobotServiceImpl>(context);
  sensor_service_ = std::make_unique<SensorServiceImpl>(context);
  calibration_service_ = std::make_unique<CalibrationServiceImpl>(context);
  teaching_service_ = std::make_unique<TeachingServiceImpl>(context);
  localisation_service_ = std::make_unique<LocalisationServiceImpl>(context);
  execution_service_ = std::make_unique<ExecutionServiceImpl>(context);
  operations_service_ = std::make_unique<OperationsServiceImpl>(context);
  health_service_ = std::make_unique<HealthServiceImpl>(std::set<std::string>{
      cell::v1::CellService::service_full_name(), cell::v1::RobotService::service_full_name(),
      cell::v1::SensorService::service_full_name(),
      cell::v1::CalibrationService::service_full_name(),
      cell::v1::TeachingService::service_full_name(),
      cell::v1::LocalisationService::service_full_name(),
      cell::v1::ExecutionService::service_full_name(),
      cell::v1::OperationsService::service_full_name()});
  for (const auto& make : extra_services) extra_services_.push_back(make(context));

  grpc::EnableDefaultHealthCheckService(false);
  grpc::reflection::InitProtoReflectionServerBuilderPlugin();
  grpc::ServerBuilder builder;
  int port = 0;
  builder.AddListeningPort(listen_address, grpc::InsecureServerCredentials(), &port);
  builder.RegisterService(cell_service_.get());
  builder.RegisterService(robot_service_.get());
  builder.RegisterService(sensor_service_.get());
  builder.RegisterService(calibration_service_.get());
  builder.RegisterService(teaching_service_.get());
  builder.RegisterService(localisation_service_.get());
  builder.RegisterService(execution_service_.get());
  builder.RegisterService(operations_service_.get());
  builder.RegisterService(health_service_.get());
  for (const auto& service : extra_services_) builder.RegisterService(service.get());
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
