#pragma once

// cell.v1.SimService: the mock cell's simulation API (ground truth, faults, clock control, the
// conveyor). Served only by a server whose hardware is the mock cell (its own target,
// cellsrv_api_sim, so that the rest of the API does not link the simulator); the server's
// procedures never see it.

#include "cell/v1/sim_service.grpc.pb.h"
#include "cellsrv/api/server.h"
#include "cellsrv/api/service_context.h"
#include "cellsrv/drivers/sim/mock_cell.h"

namespace cellsrv::api {

class SimServiceImpl final : public cell::v1::SimService::Service {
 public:
  SimServiceImpl(sim::MockCell& mock, const ServiceContext& context) : mock_(mock), ctx_(context) {}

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
  grpc::Status CrashTool(grpc::ServerContext* context, const cell::v1::CrashToolRequest* request,
                         cell::v1::CrashToolResponse* response) override;
  grpc::Status GetScanTruth(grpc::ServerContext* context,
                            const cell::v1::GetScanTruthRequest* request,
                            cell::v1::GetScanTruthResponse* response) override;

 private:
  sim::MockCell& mock_;
  ServiceContext ctx_;
};

/// Registers the SimService of `mock` with an ApiServer (`mock` must outlive the server).
ApiServer::ServiceFactory SimServiceFactory(sim::MockCell& mock);

}  // namespace cellsrv::api
