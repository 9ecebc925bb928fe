#pragma once

// to_proto / from_proto of the shared shapes (geometry.proto, times, joints). Wire units are
// millimetres and degrees; the core's are millimetres and radians. FromProto* validate and throw
// Error kInvalidArgument naming the request field.

#include <string>
#include <vector>

#include <google/protobuf/duration.pb.h>
#include <google/protobuf/repeated_field.h>
#include <google/protobuf/timestamp.pb.h>

#include "cell/v1/geometry.pb.h"
#include "cellsrv/cell/operations.h"
#include "cellsrv/drivers/cell_time.h"
#include "cellsrv/drivers/pose.h"
#include "cellsrv/drivers/robot_types.h"

namespace cellsrv::api {

google::protobuf::Timestamp ToProto(SystemTime time);
/// A time on the cell clock as the duration since the clock's epoch.
google::protobuf::Duration ToProtoDuration(CellTime time);
google::protobuf::Duration ToProtoDuration(CellDuration duration);
cell::v1::Pose ToProto(const Pose& pose);
cell::v1::Vector3Mm ToProtoVector(const Eigen::Vector3d& p_mm);
cell::v1::Polyline ToProtoPolyline(const std::vector<Eigen::Vector3d>& points_mm);
/// Appends the six joints in degrees.
void JointsToDegrees(const JointVector& joints_rad, google::protobuf::RepeatedField<double>* out);

/// Checks and converts a wire pose; throws Error kInvalidArgument naming `field` (and the
/// sub-field) when it is missing, non-finite or its quaternion is not unit length within 1e-6.
Pose FromProto(const cell::v1::Pose& pose, const std::string& field, bool present = true);
/// Six joint angles [deg] to radians; throws kInvalidArgument naming `field`.
JointVector JointsFromDegrees(const google::protobuf::RepeatedField<double>& degrees,
                              const std::string& field);

}  // namespace cellsrv::api
