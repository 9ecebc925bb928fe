#pragma once

// cell.v1.OperationsService: get, list, cancel, wait for and watch long-running operations.

#include "cell/v1/operations_service.grpc.pb.h"
#include "cellsrv/api/service_context.h"

namespace cellsrv::api {

class OperationsServiceImpl final : public cell::v1::OperationsService::Service {
 public:
  explicit OperationsServiceImpl(const ServiceContext& context) : ctx_(context) {}

  grpc::Status GetOperation(grpc::ServerContext* context,
                            const cell::v1::GetOperationRequest* request,
                            cell::v1::GetOperationResponse* response) override;
  grpc::Status ListOperations(grpc::ServerContext* context,
                              const cell::v1::ListOperationsRequest* request,
                              cell::v1::ListOperationsResponse* response) override;
  grpc::Status CancelOperation(grpc::ServerContext* context,
                               const cell::v1::CancelOperationRequest* request,
                               cell::v1::CancelOperationResponse* response) override;
  grpc::Status WaitOperation(grpc::ServerContext* context,
                             const cell::v1::WaitOperationRequest* request,
                             cell::v1::WaitOperationResponse* response) override;
  grpc::Status WatchOperation(
      grpc::ServerContext* context, const cell::v1::WatchOperationRequest* request,
      grpc::ServerWriter<cell::v1::WatchOperationResponse>* writer) override;

 private:
  ServiceContext ctx_;
};

}  // namespace cellsrv::api
