#include "cellsrv/api/calibration_service.h"

#include <cmath>

#include <fmt/format.h>

#include "cellsrv/api/convert_calibration.h"
#include "cellsrv/storage/database.h"

namespace cellsrv::api {

void CalibrationServiceImpl::RegisterResults(OperationResults& results) {
  results.Register<LaserCalibrationResult, cell::v1::CalibrateLaserResult>(
      [](const LaserCalibrationResult& r) { return ToProto(r); });
  results.Register<ToolCalibrationResult, cell::v1::CalibrateToolResult>(
      [](const ToolCalibrationResult& r) { return ToProto(r); });
  results.Register<OverheadCalibrationResult, cell::v1::CalibrateOverheadCameraResult>(
      [](const OverheadCalibrationResult& r) { return ToProto(r); });
  results.Register<VerifyCalibrationResult, cell::v1::VerifyCalibrationResult>(
      [](const VerifyCalibrationResult& r) { return ToProto(r); });
}

grpc::Status CalibrationServiceImpl::CalibrateLaser(grpc::ServerContext* context,
                                                    const cell::v1::CalibrateLaserRequest* request,
                                                    cell::v1::CalibrateLaserResponse* response) {
  return Handle("CalibrationService.CalibrateLaser", ctx_.gate, [&] {
    *response->mutable_operation() = ctx_.results.ToProto(
        ctx_.cell.StartCalibrateLaser(FromProto(*request), CommandFrom(*context)));
  });
}

grpc::Status CalibrationServiceImpl::CalibrateTool(grpc::ServerContext* context,
                                                   const cell::v1::CalibrateToolRequest* request,
                                                   cell::v1::CalibrateToolResponse* response) {
  return Handle("CalibrationService.CalibrateTool", ctx_.gate, [&] {
    *response->mutable_operation() = ctx_.results.ToProto(
        ctx_.cell.StartCalibrateTool(FromProto(*request), CommandFrom(*context)));
  });
}

grpc::Status CalibrationServiceImpl::CalibrateOverheadCamera(
    grpc::ServerContext* context, const cell::v1::CalibrateOverheadCameraRequest* request,
    cell::v1::CalibrateOverheadCameraResponse* response) {
  return Handle("CalibrationService.CalibrateOverheadCamera", ctx_.gate, [&] {
    *response->mutable_operation() = ctx_.results.ToProto(
        ctx_.cell.StartCalibrateOverheadCamera(FromProto(*request), CommandFrom(*context)));
  });
}

grpc::Status CalibrationServiceImpl::VerifyCalibration(
    grpc::ServerContext* context, const cell::v1::VerifyCalibrationRequest* request,
    cell::v1::VerifyCalibrationResponse* response) {
  return Handle("CalibrationService.VerifyCalibration", ctx_.gate, [&] {
    VerifyCalibrationRequest r;
    if (!request->name().empty()) {
      r.calibration_id = ParseResourceName(request->name(), "calibrations", "name");
    }
    r.kind = CalibrationKindFromProto(request->kind(), "kind");
    if (!std::isfinite(request->tolerance_mm())) {
      throw Error(ErrorCode::kInvalidArgument, "NOT_FINITE", "tolerance_mm must be finite",
                  "tolerance_mm");
    }
    if (request->tolerance_mm() != 0.0) r.tolerance_mm = request->tolerance_mm();
    *response->mutable_operation() =
        ctx_.results.ToProto(ctx_.cell.StartVerifyCalibration(r, CommandFrom(*context)));
  });
}

grpc::Status CalibrationServiceImpl::GetCalibration(grpc::ServerContext*,
                                                    const cell::v1::GetCalibrationRequest* request,
                                                    cell::v1::GetCalibrationResponse* response) {
  return Handle("CalibrationService.GetCalibration", ctx_.gate, [&] {
    const std::string id = ParseResourceName(request->name(), "calibrations", "name");
    *response->mutable_calibration() = ToProto(ctx_.cell.WithDatabase(
        [&](storage::Database& db) { return storage::CalibrationRepository(db).Get(id); }));
  });
}

grpc::Status CalibrationServiceImpl::ListCalibrations(
    grpc::ServerContext*, const cell::v1::ListCalibrationsRequest* request,
    cell::v1::ListCalibrationsResponse* response) {
  return Handle("CalibrationService.ListCalibrations", ctx_.gate, [&] {
    const storage::PageRequest page = PageOf(request->page_size(), request->page_token());
    const auto kind = CalibrationKindFromProto(request->kind(), "kind");
    const auto result = ctx_.cell.WithDatabase(
        [&](storage::Database& db) { return storage::CalibrationRepository(db).List(page, kind); });
    for (const auto& c : result.items) *response->add_calibrations() = ToProto(c);
    response->set_next_page_token(result.next_page_token);
  });
}

grpc::Status CalibrationServiceImpl::ActivateCalibration(
    grpc::ServerContext* context, const cell::v1::ActivateCalibrationRequest* request,
    cell::v1::ActivateCalibrationResponse* response) {
  return Handle("CalibrationService.ActivateCalibration", ctx_.gate, [&] {
    const std::string id = ParseResourceName(request->name(), "calibrations", "name");
    *response->mutable_calibration() =
        ToProto(ctx_.cell.ActivateCalibration(id, CommandFrom(*context)));
  });
}

grpc::Status CalibrationServiceImpl::DeleteCalibration(
    grpc::ServerContext*, const cell::v1::DeleteCalibrationRequest* request,
    cell::v1::DeleteCalibrationResponse*) {
  return Handle("CalibrationService.DeleteCalibration", ctx_.gate, [&] {
    const std::string id = ParseResourceName(request->name(), "calibrations", "name");
    ctx_.cell.WithDatabase(
        [&](storage::Database& db) { storage::CalibrationRepository(db).Delete(id); });
  });
}

}  // namespace cellsrv::api
