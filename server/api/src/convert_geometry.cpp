#include "cellsrv/api/convert_geometry.h"

#include <cmath>

#include <fmt/format.h>
#include <google/protobuf/util/time_util.h>

#include "cellsrv/api/status.h"
#include "cellsrv/drivers/units.h"

namespace cellsrv::api {

namespace {

[[noreturn]] void ThrowBadPose(const std::string& field, const std::string& why) {
  throw Error(ErrorCode::kInvalidArgument, "INVALID_POSE", fmt::format("{} {}", field, why), field);
}

}  // namespace

google::protobuf::Timestamp ToProto(SystemTime time) {
  return google::protobuf::util::TimeUtil::NanosecondsToTimestamp(
      std::chrono::duration_cast<std::chrono::nanoseconds>(time.time_since_epoch()).count());
}

google::protobuf::Duration ToProtoDuration(CellTime time) {
  return ToProtoDuration(time.time_since_epoch());
}

google::protobuf::Duration ToProtoDuration(CellDuration duration) {
  return google::protobuf::util::TimeUtil::NanosecondsToDuration(
      std::chrono::duration_cast<std::chrono::nanoseconds>(duration).count());
}

cell::v1::Pose ToProto(const Pose& pose) {
  cell::v1::Pose out;
  *out.mutable_position() = ToProtoVector(pose.position_mm);
  out.mutable_orientation()->set_w(pose.orientation.w());
  out.mutable_orientation()->set_x(pose.orientation.x());
  out.mutable_orientation()->set_y(pose.orientation.y());
  out.mutable_orientation()->set_z(pose.orientation.z());
  return out;
}

cell::v1::Vector3Mm ToProtoVector(const Eigen::Vector3d& p_mm) {
  cell::v1::Vector3Mm out;
  out.set_x_mm(p_mm.x());
  out.set_y_mm(p_mm.y());
  out.set_z_mm(p_mm.z());
  return out;
}

cell::v1::Polyline ToProtoPolyline(const std::vector<Eigen::Vector3d>& points_mm) {
  cell::v1::Polyline out;
  for (const auto& p : points_mm) *out.add_points() = ToProtoVector(p);
  return out;
}

void JointsToDegrees(const JointVector& joints_rad, google::protobuf::RepeatedField<double>* out) {
  for (int i = 0; i < kNumJoints; ++i) out->Add(joints_rad[i] * kDegPerRad);
}

Pose FromProto(const cell::v1::Pose& pose, const std::string& field, bool present) {
  if (!present) ThrowRequired(field);
  if (!pose.has_position()) ThrowRequired(field + ".position");
  if (!pose.has_orientation()) ThrowRequired(field + ".orientation");
  const auto& p = pose.position();
  const auto& q = pose.orientation();
  Pose out;
  out.position_mm = Eigen::Vector3d(p.x_mm(), p.y_mm(), p.z_mm());
  out.orientation = Eigen::Quaterniond(q.w(), q.x(), q.y(), q.z());
  if (!out.position_mm.allFinite()) ThrowBadPose(field + ".position", "must be finite");
  if (!out.orientation.coeffs().allFinite()) ThrowBadPose(field + ".orientation", "must be finite");
  const double norm = out.orientation.norm();
  if (std::abs(norm - 1.0) > 1e-6) {
    ThrowBadPose(field + ".orientation",
                 fmt::format("must be a unit quaternion, its norm is {:.9f}", norm));
  }
  out.orientation.normalize();
  return out;
}

JointVector JointsFromDegrees(const google::protobuf::RepeatedField<double>& degrees,
                              const std::string& field) {
  if (degrees.size() != kNumJoints) {
    throw Error(
        ErrorCode::kInvalidArgument, "INVALID_JOINTS",
        fmt::format("{} must hold {} joint values, got {}", field, kNumJoints, degrees.size()),
        field);
  }
  JointVector q;
  for (int i = 0; i < kNumJoints; ++i) {
    if (!std::isfinite(degrees[i])) {
      throw Error(ErrorCode::kInvalidArgument, "INVALID_JOINTS",
                  fmt::format("{}[{}] must be finite, got {}", field, i, degrees[i]),
                  fmt::format("{}[{}]", field, i));
    }
    q[i] = degrees[i] * kRadPerDeg;
  }
  return q;
}

}  // namespace cellsrv::api
