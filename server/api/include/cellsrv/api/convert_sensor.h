#pragma once

// to_proto of the sensors' vocabulary (sensor_service.proto).

#include "cell/v1/sensor_service.pb.h"
#include "cellsrv/cell/paired_scans.h"
#include "cellsrv/drivers/profile_scanner.h"

namespace cellsrv::api {

cell::v1::Profile ToProto(const Profile& profile);
cell::v1::ScannerMode ToProto(ScannerMode mode);
/// A profile and its latched pose (or `pose_missing`).
cell::v1::StreamScanResponse ToProto(const ScanSample& sample);

}  // namespace cellsrv::api
