#pragma once

// cell.v1.RobotService: the arm's state and stream, MoveTo, Jog, Stop, ResetProtectiveStop,
// SetTool. Commands take the lease id from the request metadata.

#include "cell/v1/robot_service.grpc.pb.h"
#include "cellsrv/api/service_context.h"

namespace cellsrv::api {

class RobotServiceImpl final : public cell::v1::RobotService::Service {
 public:
  explicit RobotServiceImpl(const ServiceContext& context) : ctx_(context) {}
  /// The result types of the operations this service starts (move_to).
  static void RegisterResults(OperationResults& results);

  grpc::Status GetRobotState(grpc::ServerContext* context,
                             const cell::v1::GetRobotStateRequest* request,
                             cell::v1::GetRobotStateResponse* response) override;
  grpc::Status StreamRobotState(
      grpc::ServerContext* context, const cell::v1::StreamRobotStateRequest* request,
      grpc::ServerWriter<cell::v1::StreamRobotStateResponse>* writer) override;
  grpc::Status MoveTo(grpc::ServerContext* context, const cell::v1::MoveToRequest* request,
                      cell::v1::MoveToResponse* response) override;
  grpc::Status Jog(grpc::ServerContext* context, const cell::v1::JogRequest* request,
                   cell::v1::JogResponse* response) override;
  grpc::Status Stop(grpc::ServerContext* context, const cell::v1::StopRequest* request,
                    cell::v1::StopResponse* response) override;
  grpc::Status ResetProtectiveStop(grpc::ServerContext* context,
                                   const cell::v1::ResetProtectiveStopRequest* request,
                                   cell::v1::ResetProtectiveStopResponse* response) override;
  grpc::Status SetTool(grpc::ServerContext* context, const cell::v1::SetToolRequest* request,
                       cell::v1::SetToolResponse* response) override;

 private:
  ServiceContext ctx_;
};

}  // namespace cellsrv::api
