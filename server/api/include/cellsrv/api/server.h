#pragma once

// The gRPC edge of the cell server: CellService, RobotService, SensorService,
// OperationsService, any extra services (the mock cell's SimService), the standard
// grpc.health.v1.Health service and server reflection on one grpc::Server.

#include <chrono>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include <grpcpp/grpcpp.h>

#include "cellsrv/api/operation_results.h"
#include "cellsrv/api/service_context.h"
#include "cellsrv/api/status.h"
#include "cellsrv/cell/cell.h"

namespace cellsrv::api {

class CellServiceImpl;
class RobotServiceImpl;
class SensorServiceImpl;
class CalibrationServiceImpl;
class TeachingServiceImpl;
class LocalisationServiceImpl;
class ExecutionServiceImpl;
class OperationsServiceImpl;
class HealthServiceImpl;

class ApiServer {
 public:
  /// Builds a service beyond the standard ones with the server's context (the Cell, the call
  /// gate, the result registry).
  using ServiceFactory = std::function<std::unique_ptr<grpc::Service>(const ServiceContext&)>;

  /// The result registry of every standard service.
  static OperationResults StandardResults();

  /// Starts serving on `listen_address` ("host:port"; port 0 picks a free one). Throws Error
  /// kUnavailable (reason LISTEN_FAILED) when the address cannot be bound, and kInternal
  /// (UNREGISTERED_RESULT) when an operation kind of the Cell has no registered result.
  ApiServer(Cell& cell, const std::string& listen_address,
            const std::vector<ServiceFactory>& extra_services = {});
  ~ApiServer();
  ApiServer(const ApiServer&) = delete;
  ApiServer& operator=(const ApiServer&) = delete;

  /// The bound address, e.g. "127.0.0.1:50051".
  const std::string& address() const { return address_; }

  /// An in-process channel to this server (for tests and tools).
  std::shared_ptr<grpc::Channel> InProcessChannel();

  /// Graceful stop: health goes NOT_SERVING, new calls are refused, the cell's operations are
  /// cancelled, and in-flight calls get until `drain` to finish before they are cancelled.
  void Shutdown(std::chrono::milliseconds drain);

  /// Blocks until the server has shut down.
  void Wait();

 private:
  Cell& cell_;
  CallGate gate_;
  OperationResults results_;
  std::unique_ptr<CellServiceImpl> cell_service_;
  std::unique_ptr<RobotServiceImpl> robot_service_;
  std::unique_ptr<SensorServiceImpl> sensor_service_;
  std::unique_ptr<CalibrationServiceImpl> calibration_service_;
  std::unique_ptr<TeachingServiceImpl> teaching_service_;
  std::unique_ptr<LocalisationServiceImpl> localisation_service_;
  std::unique_ptr<ExecutionServiceImpl> execution_service_;
  std::unique_ptr<OperationsServiceImpl> operations_service_;
  std::unique_ptr<HealthServiceImpl> health_service_;
  std::vector<std::unique_ptr<grpc::Service>> extra_services_;
  std::unique_ptr<grpc::Server> server_;
  std::string address_;
  bool shut_down_ = false;
};

}  // namespace cellsrv::api
