#pragma once

// cell.v1.TeachingService: the edge models (create from a profile, get, list, delete),
// locating one in a profile, coarse teaching (an operation that moves the robot; the lease id
// comes from the request metadata) and the taught paths (get, list, delete).

#include "cell/v1/teaching_service.grpc.pb.h"
#include "cellsrv/api/service_context.h"

namespace cellsrv::api {

class TeachingServiceImpl final : public cell::v1::TeachingService::Service {
 public:
  explicit TeachingServiceImpl(const ServiceContext& context) : ctx_(context) {}
  /// The result types of the operations this service starts.
  static void RegisterResults(OperationResults& results);

  grpc::Status CreateEdgeModel(grpc::ServerContext* context,
                               const cell::v1::CreateEdgeModelRequest* request,
                               cell::v1::CreateEdgeModelResponse* response) override;
  grpc::Status GetEdgeModel(grpc::ServerContext* context,
                            const cell::v1::GetEdgeModelRequest* request,
                            cell::v1::GetEdgeModelResponse* response) override;
  grpc::Status ListEdgeModels(grpc::ServerContext* context,
                              const cell::v1::ListEdgeModelsRequest* request,
                              cell::v1::ListEdgeModelsResponse* response) override;
  grpc::Status DeleteEdgeModel(grpc::ServerContext* context,
                               const cell::v1::DeleteEdgeModelRequest* request,
                               cell::v1::DeleteEdgeModelResponse* response) override;
  grpc::Status LocateEdge(grpc::ServerContext* context, const cell::v1::LocateEdgeRequest* request,
                          cell::v1::LocateEdgeResponse* response) override;
  grpc::Status TeachCoarsePath(grpc::ServerContext* context,
                               const cell::v1::TeachCoarsePathRequest* request,
                               cell::v1::TeachCoarsePathResponse* response) override;
  grpc::Status CreateTeachingSession(grpc::ServerContext* context,
                                     const cell::v1::CreateTeachingSessionRequest* request,
                                     cell::v1::CreateTeachingSessionResponse* response) override;
  grpc::Status GetTeachingSession(grpc::ServerContext* context,
                                  const cell::v1::GetTeachingSessionRequest* request,
                                  cell::v1::GetTeachingSessionResponse* response) override;
  grpc::Status DeleteTeachingSession(grpc::ServerContext* context,
                                     const cell::v1::DeleteTeachingSessionRequest* request,
                                     cell::v1::DeleteTeachingSessionResponse* response) override;
  grpc::Status LocateInSession(grpc::ServerContext* context,
                               const cell::v1::LocateInSessionRequest* request,
                               cell::v1::LocateInSessionResponse* response) override;
  grpc::Status ChooseCandidate(grpc::ServerContext* context,
                               const cell::v1::ChooseCandidateRequest* request,
                               cell::v1::ChooseCandidateResponse* response) override;
  grpc::Status AlignSensor(grpc::ServerContext* context,
                           const cell::v1::AlignSensorRequest* request,
                           cell::v1::AlignSensorResponse* response) override;
  grpc::Status RecordPoint(grpc::ServerContext* context,
                           const cell::v1::RecordPointRequest* request,
                           cell::v1::RecordPointResponse* response) override;
  grpc::Status FinishTeachingSession(grpc::ServerContext* context,
                                     const cell::v1::FinishTeachingSessionRequest* request,
                                     cell::v1::FinishTeachingSessionResponse* response) override;
  grpc::Status TeachFinePath(grpc::ServerContext* context,
                             const cell::v1::TeachFinePathRequest* request,
                             cell::v1::TeachFinePathResponse* response) override;
  grpc::Status GetPath(grpc::ServerContext* context, const cell::v1::GetPathRequest* request,
                       cell::v1::GetPathResponse* response) override;
  grpc::Status ListPaths(grpc::ServerContext* context, const cell::v1::ListPathsRequest* request,
                         cell::v1::ListPathsResponse* response) override;
  grpc::Status DeletePath(grpc::ServerContext* context, const cell::v1::DeletePathRequest* request,
                          cell::v1::DeletePathResponse* response) override;

 private:
  ServiceContext ctx_;
};

}  // namespace cellsrv::api
