#pragma once

// gRPC service implementations: validate the request, call the Cell, convert the answer.
// Threading: gRPC's synchronous server calls handlers from its thread pool; the Cell is
// thread-safe.

#include "cell/v1/cell_service.grpc.pb.h"
#include "cell/v1/operation.grpc.pb.h"
#include "cell/v1/sim_service.grpc.pb.h"
#include "server/api/status.h"
#include "server/cell/cell.h"

namespace cellsrv::api {

class CellServiceImpl final : public cell::v1::CellService::Service {
 public:
  CellServiceImpl(Cell& cell, CallGate& gate) : cell_(cell), gate_(gate) {}

  grpc::Status GetCellInfo(grpc::ServerContext* context,
                           const cell::v1::GetCellInfoRequest* request,
                           cell::v1::GetCellInfoResponse* response) override;
  grpc::Status GetCellState(grpc::ServerContext* context,
                            const cell::v1::GetCellStateRequest* request,
                            cell::v1::GetCellStateResponse* response) override;
  grpc::Status BackupDatabase(grpc::ServerContext* context,
                              const cell::v1::BackupDatabaseRequest* request,
                              cell::v1::BackupDatabaseResponse* response) override;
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
  grpc::Status GetLatestProfile(grpc::ServerContext* context,
                                const cell::v1::GetLatestProfileRequest* request,
                                cell::v1::GetLatestProfileResponse* response) override;
  grpc::Status StreamProfiles(
      grpc::ServerContext* context, const cell::v1::StreamProfilesRequest* request,
      grpc::ServerWriter<cell::v1::StreamProfilesResponse>* writer) override;
  grpc::Status StartProfileScanner(grpc::ServerContext* context,
                                   const cell::v1::StartProfileScannerRequest* request,
                                   cell::v1::StartProfileScannerResponse* response) override;
  grpc::Status StopProfileScanner(grpc::ServerContext* context,
                                  const cell::v1::StopProfileScannerRequest* request,
                                  cell::v1::StopProfileScannerResponse* response) override;
  grpc::Status TriggerProfile(grpc::ServerContext* context,
                              const cell::v1::TriggerProfileRequest* request,
                              cell::v1::TriggerProfileResponse* response) override;
  grpc::Status GetCameraImage(grpc::ServerContext* context,
                              const cell::v1::GetCameraImageRequest* request,
                              cell::v1::GetCameraImageResponse* response) override;

 private:
  Cell& cell_;
  CallGate& gate_;
};

class OperationsServiceImpl final : public cell::v1::OperationsService::Service {
 public:
  OperationsServiceImpl(Cell& cell, CallGate& gate) : cell_(cell), gate_(gate) {}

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
  Cell& cell_;
  CallGate& gate_;
};

/// The mock cell's simulation API; registered only when the cell is the mock cell.
class SimServiceImpl final : public cell::v1::SimService::Service {
 public:
  SimServiceImpl(sim::MockCell& mock, CallGate& gate) : mock_(mock), gate_(gate) {}

  grpc::Status GetRobotTruth(grpc::ServerContext* context,
                             const cell::v1::GetRobotTruthRequest* request,
                             cell::v1::GetRobotTruthResponse* response) override;
  grpc::Status InjectRobotFault(grpc::ServerContext* context,
                                const cell::v1::InjectRobotFaultRequest* request,
                                cell::v1::InjectRobotFaultResponse* response) override;
  grpc::Status GetSimClock(grpc::ServerContext* context,
                           const cell::v1::GetSimClockRequest* request,
                           cell::v1::GetSimClockResponse* response) override;
  grpc::Status SetSimClock(grpc::ServerContext* context,
                           const cell::v1::SetSimClockRequest* request,
                           cell::v1::SetSimClockResponse* response) override;
  grpc::Status StepSimClock(grpc::ServerContext* context,
                            const cell::v1::StepSimClockRequest* request,
                            cell::v1::StepSimClockResponse* response) override;
  grpc::Status GetSensorTruth(grpc::ServerContext* context,
                              const cell::v1::GetSensorTruthRequest* request,
                              cell::v1::GetSensorTruthResponse* response) override;
  grpc::Status GetFeatureCurve(grpc::ServerContext* context,
                               const cell::v1::GetFeatureCurveRequest* request,
                               cell::v1::GetFeatureCurveResponse* response) override;
  grpc::Status PlacePart(grpc::ServerContext* context, const cell::v1::PlacePartRequest* request,
                         cell::v1::PlacePartResponse* response) override;
  grpc::Status InjectScannerFault(grpc::ServerContext* context,
                                  const cell::v1::InjectScannerFaultRequest* request,
                                  cell::v1::InjectScannerFaultResponse* response) override;

 private:
  sim::MockCell& mock_;
  CallGate& gate_;
};

}  // namespace cellsrv::api
