#pragma once

// gRPC service implementations: validate the request, call the Cell, convert the answer.
// Threading: gRPC's synchronous server calls handlers from its thread pool; the Cell is
// thread-safe.

#include "cell/v1/cell_service.grpc.pb.h"
#include "cell/v1/operation.grpc.pb.h"
#include "server/cell/cell.h"

namespace cellsrv::api {

class CellServiceImpl final : public cell::v1::CellService::Service {
 public:
  explicit CellServiceImpl(Cell& cell) : cell_(cell) {}

  grpc::Status GetCellInfo(grpc::ServerContext* context, const cell::v1::GetCellInfoRequest* request,
                           cell::v1::GetCellInfoResponse* response) override;
  grpc::Status GetCellState(grpc::ServerContext* context,
                            const cell::v1::GetCellStateRequest* request,
                            cell::v1::GetCellStateResponse* response) override;
  grpc::Status BackupDatabase(grpc::ServerContext* context,
                              const cell::v1::BackupDatabaseRequest* request,
                              cell::v1::BackupDatabaseResponse* response) override;

 private:
  Cell& cell_;
};

class OperationsServiceImpl final : public cell::v1::OperationsService::Service {
 public:
  explicit OperationsServiceImpl(Cell& cell) : cell_(cell) {}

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
  grpc::Status WatchOperation(grpc::ServerContext* context,
                              const cell::v1::WatchOperationRequest* request,
                              grpc::ServerWriter<cell::v1::WatchOperationResponse>* writer) override;

 private:
  Cell& cell_;
};

}  // namespace cellsrv::api
