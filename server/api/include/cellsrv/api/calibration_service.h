#pragma once

// cell.v1.CalibrationService: the calibration procedures (operations that move the robot; the
// lease id comes from the request metadata) and the calibration versions (get, list, activate,
// delete).

#include "cell/v1/calibration_service.grpc.pb.h"
#include "cellsrv/api/service_context.h"

namespace cellsrv::api {

class CalibrationServiceImpl final : public cell::v1::CalibrationService::Service {
 public:
  explicit CalibrationServiceImpl(const ServiceContext& context) : ctx_(context) {}
  /// The result types of the operations this service starts.
  static void RegisterResults(OperationResults& results);

  grpc::Status CalibrateLaser(grpc::ServerContext* context,
                              const cell::v1::CalibrateLaserRequest* request,
                              cell::v1::CalibrateLaserResponse* response) override;
  grpc::Status CalibrateTool(grpc::ServerContext* context,
                             const cell::v1::CalibrateToolRequest* request,
                             cell::v1::CalibrateToolResponse* response) override;
  grpc::Status CalibrateOverheadCamera(
      grpc::ServerContext* context, const cell::v1::CalibrateOverheadCameraRequest* request,
      cell::v1::CalibrateOverheadCameraResponse* response) override;
  grpc::Status VerifyCalibration(grpc::ServerContext* context,
                                 const cell::v1::VerifyCalibrationRequest* request,
                                 cell::v1::VerifyCalibrationResponse* response) override;
  grpc::Status GetCalibration(grpc::ServerContext* context,
                              const cell::v1::GetCalibrationRequest* request,
                              cell::v1::GetCalibrationResponse* response) override;
  grpc::Status ListCalibrations(grpc::ServerContext* context,
                                const cell::v1::ListCalibrationsRequest* request,
                                cell::v1::ListCalibrationsResponse* response) override;
  grpc::Status ActivateCalibration(grpc::ServerContext* context,
                                   const cell::v1::ActivateCalibrationRequest* request,
                                   cell::v1::ActivateCalibrationResponse* response) override;
  grpc::Status DeleteCalibration(grpc::ServerContext* context,
                                 const cell::v1::DeleteCalibrationRequest* request,
                                 cell::v1::DeleteCalibrationResponse* response) override;

 private:
  ServiceContext ctx_;
};

}  // namespace cellsrv::api
