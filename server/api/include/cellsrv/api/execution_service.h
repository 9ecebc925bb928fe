#pragma once

// cell.v1.ExecutionService: ExecutePath (an operation that moves the robot), the stored runs
// (get, list) and the running execution's tracking error as a server stream.

#include "cell/v1/execution_service.grpc.pb.h"
#include "cellsrv/api/service_context.h"

namespace cellsrv::api {

class ExecutionServiceImpl final : public cell::v1::ExecutionService::Service {
 public:
  explicit ExecutionServiceImpl(const ServiceContext& context) : ctx_(context) {}
  /// The result types of the operations this service starts.
  static void RegisterResults(OperationResults& results);

  grpc::Status ExecutePath(grpc::ServerContext* context,
                           const cell::v1::ExecutePathRequest* request,
                           cell::v1::ExecutePathResponse* response) override;
  grpc::Status GetRun(grpc::ServerContext* context, const cell::v1::GetRunRequest* request,
                      cell::v1::GetRunResponse* response) override;
  grpc::Status ListRuns(grpc::ServerContext* context, const cell::v1::ListRunsRequest* request,
                        cell::v1::ListRunsResponse* response) override;
  grpc::Status StreamTrackingError(
      grpc::ServerContext* context, const cell::v1::StreamTrackingErrorRequest* request,
      grpc::ServerWriter<cell::v1::StreamTrackingErrorResponse>* writer) override;

 private:
  ServiceContext ctx_;
};

}  // namespace cellsrv::api
