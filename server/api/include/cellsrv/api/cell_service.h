#pragma once

// cell.v1.CellService: what the cell is, its state, the database backup and the control lease.
// Threading: gRPC's synchronous server calls handlers from its thread pool; the Cell is
// thread-safe.

#include "cell/v1/cell_service.grpc.pb.h"
#include "cellsrv/api/service_context.h"

namespace cellsrv::api {

class CellServiceImpl final : public cell::v1::CellService::Service {
 public:
  explicit CellServiceImpl(const ServiceContext& context) : ctx_(context) {}
  /// The result types of the operations this service starts (backup_database).
  static void RegisterResults(OperationResults& results);

  grpc::Status GetCellInfo(grpc::ServerContext* context,
                           const cell::v1::GetCellInfoRequest* request,
                           cell::v1::GetCellInfoResponse* response) override;
  grpc::Status GetCellState(grpc::ServerContext* context,
                            const cell::v1::GetCellStateRequest* request,
                            cell::v1::GetCellStateResponse* response) override;
  grpc::Status BackupDatabase(grpc::ServerContext* context,
                              const cell::v1::BackupDatabaseRequest* request,
                              cell::v1::BackupDatabaseResponse* response) override;
  grpc::Status KeepControl(grpc::ServerContext* context,
                           grpc::ServerReaderWriter<cell::v1::KeepControlResponse,
                                                    cell::v1::KeepControlRequest>* stream) override;

 private:
  ServiceContext ctx_;
};

}  // namespace cellsrv::api
