#pragma once

// cell.v1.LocalisationService: reference parts (create by scanning, an operation that moves the
// robot; get, list, delete), LocalisePart (an operation), the localisation records (get, list)
// paths moved onto a localised part, and the overhead camera's table background (an operation).

#include "cell/v1/localisation_service.grpc.pb.h"
#include "cellsrv/api/service_context.h"

namespace cellsrv::api {

class LocalisationServiceImpl final : public cell::v1::LocalisationService::Service {
 public:
  explicit LocalisationServiceImpl(const ServiceContext& context) : ctx_(context) {}
  /// The result types of the operations this service starts.
  static void RegisterResults(OperationResults& results);

  grpc::Status CreateReferencePart(grpc::ServerContext* context,
                                   const cell::v1::CreateReferencePartRequest* request,
                                   cell::v1::CreateReferencePartResponse* response) override;
  grpc::Status GetReferencePart(grpc::ServerContext* context,
                                const cell::v1::GetReferencePartRequest* request,
                                cell::v1::GetReferencePartResponse* response) override;
  grpc::Status ListReferenceParts(grpc::ServerContext* context,
                                  const cell::v1::ListReferencePartsRequest* request,
                                  cell::v1::ListReferencePartsResponse* response) override;
  grpc::Status DeleteReferencePart(grpc::ServerContext* context,
                                   const cell::v1::DeleteReferencePartRequest* request,
                                   cell::v1::DeleteReferencePartResponse* response) override;
  grpc::Status LocalisePart(grpc::ServerContext* context,
                            const cell::v1::LocalisePartRequest* request,
                            cell::v1::LocalisePartResponse* response) override;
  grpc::Status GetLocalisation(grpc::ServerContext* context,
                               const cell::v1::GetLocalisationRequest* request,
                               cell::v1::GetLocalisationResponse* response) override;
  grpc::Status ListLocalisations(grpc::ServerContext* context,
                                 const cell::v1::ListLocalisationsRequest* request,
                                 cell::v1::ListLocalisationsResponse* response) override;
  grpc::Status DeleteLocalisation(grpc::ServerContext* context,
                                  const cell::v1::DeleteLocalisationRequest* request,
                                  cell::v1::DeleteLocalisationResponse* response) override;
  grpc::Status TransferPath(grpc::ServerContext* context,
                            const cell::v1::TransferPathRequest* request,
                            cell::v1::TransferPathResponse* response) override;
  grpc::Status CaptureTableBackground(grpc::ServerContext* context,
                                      const cell::v1::CaptureTableBackgroundRequest* request,
                                      cell::v1::CaptureTableBackgroundResponse* response) override;

 private:
  ServiceContext ctx_;
};

}  // namespace cellsrv::api
