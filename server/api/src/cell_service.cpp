#include "cellsrv/api/cell_service.h"

#include <fmt/format.h>

#include "cellsrv/api/convert_cell.h"
#include "cellsrv/api/convert_geometry.h"

namespace cellsrv::api {

void CellServiceImpl::RegisterResults(OperationResults& results) {
  results.Register<BackupResult, cell::v1::BackupDatabaseResult>([](const BackupResult& backup) {
    cell::v1::BackupDatabaseResult r;
    r.set_path(backup.path);
    r.set_size_bytes(backup.size_bytes);
    r.set_page_count(backup.page_count);
    return r;
  });
}

grpc::Status CellServiceImpl::GetCellInfo(grpc::ServerContext*, const cell::v1::GetCellInfoRequest*,
                                          cell::v1::GetCellInfoResponse* response) {
  return Handle("CellService.GetCellInfo", ctx_.gate, [&] {
    auto* info = response->mutable_info();
    info->set_server_version(Cell::version());
    info->set_cell_kind(ToProto(ctx_.cell.kind()));
    info->set_database_path(ctx_.cell.database_path());
    info->set_database_schema_version(ctx_.cell.database_schema_version());
    *info->mutable_start_time() = ToProto(ctx_.cell.start_time());
    for (const auto& d : ctx_.cell.Drivers()) *info->add_drivers() = ToProto(d);
  });
}

grpc::Status CellServiceImpl::GetCellState(grpc::ServerContext*,
                                           const cell::v1::GetCellStateRequest*,
                                           cell::v1::GetCellStateResponse* response) {
  return Handle("CellService.GetCellState", ctx_.gate, [&] {
    *response->mutable_state() = ToProto(ctx_.cell.Status(), ctx_.cell.Drivers());
  });
}

grpc::Status CellServiceImpl::BackupDatabase(grpc::ServerContext*,
                                             const cell::v1::BackupDatabaseRequest* request,
                                             cell::v1::BackupDatabaseResponse* response) {
  return Handle("CellService.BackupDatabase", ctx_.gate, [&] {
    *response->mutable_operation() =
        ctx_.results.ToProto(ctx_.cell.StartBackup(request->backup_id()));
  });
}

grpc::Status CellServiceImpl::KeepControl(
    grpc::ServerContext* context,
    grpc::ServerReaderWriter<cell::v1::KeepControlResponse, cell::v1::KeepControlRequest>* stream) {
  return Handle("CellService.KeepControl", ctx_.gate, [&] {
    ControlLease& lease = ctx_.cell.lease();
    cell::v1::KeepControlRequest request;
    if (!stream->Read(&request)) return;  // the client closed without asking
    const std::string lease_id = lease.Acquire(request.client_name(), context->peer());
    // However this handler ends, the lease ends with it (the deadman for a broken stream).
    struct EndOnExit {
      ControlLease& lease;
      const std::string& id;
      LeaseEndReason reason = LeaseEndReason::kStreamEnded;
      ~EndOnExit() { lease.End(id, reason); }
    } end_on_exit{lease, lease_id};

    cell::v1::KeepControlResponse response;
    response.set_lease_id(lease_id);
    *response.mutable_lease_timeout() = ToProtoDuration(lease.settings().timeout);
    if (request.release()) {
      end_on_exit.reason = LeaseEndReason::kReleased;
      stream->Write(response);
      return;
    }
    if (!stream->Write(response)) return;
    std::uint64_t heartbeats = 0;
    while (stream->Read(&request)) {
      if (!lease.Heartbeat(lease_id)) {
        if (ctx_.cell.operations().shutting_down()) ThrowShuttingDown("the control lease");
        throw Error(ErrorCode::kFailedPrecondition, "LEASE_EXPIRED",
                    fmt::format("the control lease ended (no heartbeat within {} ms); the robot "
                                "was stopped; take the lease again",
                                lease.settings().timeout.count()));
      }
      if (request.release()) {
        end_on_exit.reason = LeaseEndReason::kReleased;
        return;
      }
      response.set_heartbeats(++heartbeats);
      if (!stream->Write(response)) return;
    }
  });
}

}  // namespace cellsrv::api
