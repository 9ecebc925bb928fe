#pragma once

// to_proto of the robot's vocabulary (robot_service.proto).

#include "cell/v1/robot_service.pb.h"
#include "cell/v1/sensor_service.pb.h"
#include "cellsrv/drivers/robot_types.h"

namespace cellsrv::api {

cell::v1::RobotState ToProto(const RobotState& state);
cell::v1::LatchedPose ToProto(const LatchedPose& pose);

}  // namespace cellsrv::api
