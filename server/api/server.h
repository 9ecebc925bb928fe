#pragma once

// The gRPC edge of the cell server: CellService, OperationsService, SimService (mock cell only),
// the standard grpc.health.v1.Health service and server reflection on one grpc::Server.

#include <chrono>
#include <memory>
#include <string>

#include <grpcpp/grpcpp.h>

#include "server/api/status.h"
#include "server/cell/cell.h"

namespace cellsrv::api {

class CellServiceImpl;
class OperationsServiceImpl;
class HealthServiceImpl;
class SimServiceImpl;

class ApiServer {
 public:
  /// Starts serving on `listen_address` ("host:port"; port 0 picks a free one). Throws Error
  /// kUnavailable (reason LISTEN_FAILED) when the address cannot be bound.
  ApiServer(Cell& cell, const std::string& listen_address);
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
  std::unique_ptr<CellServiceImpl> cell_service_;
  std::unique_ptr<OperationsServiceImpl> operations_service_;
  std::unique_ptr<HealthServiceImpl> health_service_;
  std::unique_ptr<SimServiceImpl> sim_service_;  // mock cell only
  std::unique_ptr<grpc::Server> server_;
  std::string address_;
  bool shut_down_ = false;
};

}  // namespace cellsrv::api
