#pragma once

// Calibration messages (calibration_service.proto) to and from the core's types. Wire units are
// millimetres and degrees; the core's are millimetres and radians. FromProto* validate and
// throw Error kInvalidArgument naming the request field.

#include "cell/v1/calibration_service.pb.h"
#include "cellsrv/cell/calibration.h"
#include "cellsrv/storage/calibration_repository.h"

namespace cellsrv::api {

cell::v1::Calibration ToProto(const storage::Calibration& calibration);
cell::v1::CalibrationKind ToProto(storage::CalibrationKind kind);
/// UNSPECIFIED gives nullopt; a value the proto does not define is kInvalidArgument (`field`).
std::optional<storage::CalibrationKind> CalibrationKindFromProto(int kind,
                                                                 const std::string& field);

LaserCalibrationRequest FromProto(const cell::v1::CalibrateLaserRequest& request);
ToolCalibrationRequest FromProto(const cell::v1::CalibrateToolRequest& request);

cell::v1::CalibrateLaserResult ToProto(const LaserCalibrationResult& result);
cell::v1::CalibrateToolResult ToProto(const ToolCalibrationResult& result);
OverheadCalibrationRequest FromProto(const cell::v1::CalibrateOverheadCameraRequest& request);
cell::v1::CalibrateOverheadCameraResult ToProto(const OverheadCalibrationResult& result);
cell::v1::VerifyCalibrationResult ToProto(const VerifyCalibrationResult& result);

}  // namespace cellsrv::api
