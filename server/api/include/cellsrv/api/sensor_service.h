#pragma once

// cell.v1.SensorService: the laser profile scanner (profiles, the paired scan stream, linear
// scans) and the cameras. Commands take the lease id from the request metadata.

#include "cell/v1/sensor_service.grpc.pb.h"
#include "cellsrv/api/service_context.h"

namespace cellsrv::api {

class SensorServiceImpl final : public cell::v1::SensorService::Service {
 public:
  explicit SensorServiceImpl(const ServiceContext& context) : ctx_(context) {}
  /// The result types of the operations this service starts (scan).
  static void RegisterResults(OperationResults& results);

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
  grpc::Status StreamScan(grpc::ServerContext* context, const cell::v1::StreamScanRequest* request,
                          grpc::ServerWriter<cell::v1::StreamScanResponse>* writer) override;
  grpc::Status Scan(grpc::ServerContext* context, const cell::v1::ScanRequest* request,
                    cell::v1::ScanResponse* response) override;
  grpc::Status GetCameraImage(grpc::ServerContext* context,
                              const cell::v1::GetCameraImageRequest* request,
                              cell::v1::GetCameraImageResponse* response) override;

 private:
  ServiceContext ctx_;
};

}  // namespace cellsrv::api
