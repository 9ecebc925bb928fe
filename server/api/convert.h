#pragma once

// to_proto / from_proto between the server core's types and the wire (cell.v1). The only file
// pair that knows both sides.

#include <google/protobuf/duration.pb.h>
#include <google/protobuf/timestamp.pb.h>

#include "cell/v1/cell_service.pb.h"
#include "cell/v1/operation.pb.h"
#include "cell/v1/robot.pb.h"
#include "cellsrv/drivers/profile_scanner.h"
#include "server/cell/cell.h"

namespace cellsrv::api {

google::protobuf::Timestamp ToProto(SystemTime time);
cell::v1::Operation ToProto(const OperationSnapshot& op);
cell::v1::CellKind ToProto(CellKind kind);
cell::v1::CellMode ToProto(CellMode mode);
cell::v1::LifecycleState ToProto(Lifecycle state);
cell::v1::DriverInfo ToProto(const DriverStatus& driver);
cell::v1::Pose ToProto(const Pose& pose);
cell::v1::RobotState ToProto(const RobotState& state);
google::protobuf::Duration ToProtoDuration(CellTime time);
cell::v1::Profile ToProto(const Profile& profile);
cell::v1::ScannerMode ToProto(ScannerMode mode);
cell::v1::Vector3Mm ToProtoVector(const Eigen::Vector3d& p_mm);

/// Checks and converts a wire pose; throws Error kInvalidArgument naming `field` (and the
/// sub-field) when it is missing, non-finite or its quaternion is not unit length within 1e-6.
Pose FromProto(const cell::v1::Pose& pose, const std::string& field, bool present = true);
/// Six joint angles [deg] to radians; throws kInvalidArgument naming `field`.
JointVector JointsFromDegrees(const google::protobuf::RepeatedField<double>& degrees,
                              const std::string& field);

}  // namespace cellsrv::api
