#include "server/api/convert.h"

#include <google/protobuf/empty.pb.h>
#include <google/protobuf/util/time_util.h>
#include <spdlog/spdlog.h>

#include "google/rpc/error_details.pb.h"
#include "google/rpc/status.pb.h"
#include "server/api/status.h"

#include <cmath>

#include <fmt/format.h>

namespace cellsrv::api {

google::protobuf::Timestamp ToProto(SystemTime time) {
  return google::protobuf::util::TimeUtil::NanosecondsToTimestamp(
      std::chrono::duration_cast<std::chrono::nanoseconds>(time.time_since_epoch()).count());
}

namespace {

// Each operation kind's result type, packed into the Operation's `response` Any.
void PackResponse(const OperationSnapshot& op, google::protobuf::Any* out) {
  if (!op.response.has_value()) {
    out->PackFrom(google::protobuf::Empty());
  } else if (const auto* move = std::any_cast<MoveResult>(&op.response)) {
    cell::v1::MoveToResult r;
    *r.mutable_final_state() = ToProto(move->final_state);
    r.set_position_error_mm(move->position_error_mm);
    out->PackFrom(r);
  } else if (const auto* backup = std::any_cast<BackupResult>(&op.response)) {
    cell::v1::BackupDatabaseResult r;
    r.set_path(backup->path);
    r.set_size_bytes(backup->size_bytes);
    r.set_page_count(backup->page_count);
    out->PackFrom(r);
  } else {
    // A result type without a wire form is a server bug; say so rather than send nothing.
    spdlog::error("operation {} of kind {} has a result of type {} with no wire form", op.name(),
                  op.kind, op.response.type().name());
    out->PackFrom(google::protobuf::Empty());
  }
}

}  // namespace

cell::v1::Operation ToProto(const OperationSnapshot& op) {
  cell::v1::Operation out;
  out.set_name(op.name());
  out.set_done(op.done);
  auto* m = out.mutable_metadata();
  m->set_kind(op.kind);
  m->set_stage(op.stage);
  m->set_progress_percent(op.progress_percent);
  *m->mutable_create_time() = ToProto(op.create_time);
  *m->mutable_update_time() = ToProto(op.update_time);
  if (op.end_time) *m->mutable_end_time() = ToProto(*op.end_time);
  m->set_cancel_requested(op.cancel_requested);
  m->set_moves_robot(op.moves_robot);
  m->set_target(op.target);
  if (op.done) {
    if (op.error) {
      google::rpc::ErrorInfo info;
      info.set_reason(op.error->reason);
      info.set_domain(kErrorDomain);
      auto* status = out.mutable_error();
      status->set_code(static_cast<int>(ToGrpcCode(op.error->code)));
      status->set_message(op.error->message);
      status->add_details()->PackFrom(info);
    } else {
      PackResponse(op, out.mutable_response());
    }
  }
  return out;
}

cell::v1::CellKind ToProto(CellKind kind) {
  return kind == CellKind::kMock ? cell::v1::CELL_KIND_MOCK : cell::v1::CELL_KIND_HARDWARE;
}

cell::v1::CellMode ToProto(CellMode mode) {
  switch (mode) {
    case CellMode::kIdle:
      return cell::v1::CELL_MODE_IDLE;
    case CellMode::kBusy:
      return cell::v1::CELL_MODE_BUSY;
    case CellMode::kFault:
      return cell::v1::CELL_MODE_FAULT;
    case CellMode::kShuttingDown:
      return cell::v1::CELL_MODE_SHUTTING_DOWN;
  }
  return cell::v1::CELL_MODE_UNSPECIFIED;
}

cell::v1::LifecycleState ToProto(Lifecycle state) {
  switch (state) {
    case Lifecycle::kUnconfigured:
      return cell::v1::LIFECYCLE_STATE_UNCONFIGURED;
    case Lifecycle::kInactive:
      return cell::v1::LIFECYCLE_STATE_INACTIVE;
    case Lifecycle::kActive:
      return cell::v1::LIFECYCLE_STATE_ACTIVE;
    case Lifecycle::kFault:
      return cell::v1::LIFECYCLE_STATE_FAULT;
  }
  return cell::v1::LIFECYCLE_STATE_UNSPECIFIED;
}

cell::v1::DriverInfo ToProto(const DriverStatus& driver) {
  cell::v1::DriverInfo out;
  out.set_id(driver.id);
  out.set_type(driver.type);
  out.set_model(driver.model);
  out.set_state(ToProto(driver.state));
  out.set_fault_reason(driver.fault_reason);
  return out;
}

cell::v1::Pose ToProto(const Pose& pose) {
  cell::v1::Pose out;
  out.mutable_position()->set_x_mm(pose.position_mm.x());
  out.mutable_position()->set_y_mm(pose.position_mm.y());
  out.mutable_position()->set_z_mm(pose.position_mm.z());
  out.mutable_orientation()->set_w(pose.orientation.w());
  out.mutable_orientation()->set_x(pose.orientation.x());
  out.mutable_orientation()->set_y(pose.orientation.y());
  out.mutable_orientation()->set_z(pose.orientation.z());
  return out;
}

google::protobuf::Duration ToProtoDuration(CellTime time) {
  return google::protobuf::util::TimeUtil::NanosecondsToDuration(time.time_since_epoch().count());
}

cell::v1::Profile ToProto(const Profile& profile) {
  cell::v1::Profile out;
  out.set_sequence(profile.sequence);
  *out.mutable_exposure_start_cell_time() = ToProtoDuration(profile.exposure_start);
  *out.mutable_exposure_end_cell_time() = ToProtoDuration(profile.exposure_end);
  const int n = static_cast<int>(profile.points_mm.size());
  out.mutable_y_mm()->Reserve(n);
  out.mutable_z_mm()->Reserve(n);
  out.mutable_valid()->Reserve(n);
  out.mutable_intensity()->Reserve(n);
  int valid_count = 0;
  for (int i = 0; i < n; ++i) {
    const bool valid = i < static_cast<int>(profile.valid.size()) && profile.valid[i] != 0;
    out.add_y_mm(profile.points_mm[i].x());
    out.add_z_mm(profile.points_mm[i].y());
    out.add_valid(valid);
    out.add_intensity(i < static_cast<int>(profile.intensity.size()) ? profile.intensity[i] : 0.0f);
    valid_count += valid ? 1 : 0;
  }
  out.set_valid_count(valid_count);
  return out;
}

cell::v1::ScannerMode ToProto(ScannerMode mode) {
  return mode == ScannerMode::kFreeRunning ? cell::v1::SCANNER_MODE_FREE_RUNNING
                                           : cell::v1::SCANNER_MODE_IDLE;
}

cell::v1::Vector3Mm ToProtoVector(const Eigen::Vector3d& p_mm) {
  cell::v1::Vector3Mm out;
  out.set_x_mm(p_mm.x());
  out.set_y_mm(p_mm.y());
  out.set_z_mm(p_mm.z());
  return out;
}

namespace {

constexpr double kRadToDeg = 180.0 / M_PI;

cell::v1::RobotMode ToProto(RobotMode mode) {
  switch (mode) {
    case RobotMode::kDisabled:
      return cell::v1::ROBOT_MODE_DISABLED;
    case RobotMode::kIdle:
      return cell::v1::ROBOT_MODE_IDLE;
    case RobotMode::kMoving:
      return cell::v1::ROBOT_MODE_MOVING;
    case RobotMode::kJogging:
      return cell::v1::ROBOT_MODE_JOGGING;
    case RobotMode::kStopping:
      return cell::v1::ROBOT_MODE_STOPPING;
    case RobotMode::kProtectiveStop:
      return cell::v1::ROBOT_MODE_PROTECTIVE_STOP;
    case RobotMode::kEmergencyStop:
      return cell::v1::ROBOT_MODE_EMERGENCY_STOP;
  }
  return cell::v1::ROBOT_MODE_UNSPECIFIED;
}

cell::v1::MotionStatus ToProto(MotionStatus status) {
  switch (status) {
    case MotionStatus::kNone:
      return cell::v1::MOTION_STATUS_NONE;
    case MotionStatus::kRunning:
      return cell::v1::MOTION_STATUS_RUNNING;
    case MotionStatus::kCompleted:
      return cell::v1::MOTION_STATUS_COMPLETED;
    case MotionStatus::kStopped:
      return cell::v1::MOTION_STATUS_STOPPED;
    case MotionStatus::kAborted:
      return cell::v1::MOTION_STATUS_ABORTED;
  }
  return cell::v1::MOTION_STATUS_UNSPECIFIED;
}

[[noreturn]] void ThrowBadPose(const std::string& field, const std::string& why) {
  throw Error(ErrorCode::kInvalidArgument, "INVALID_POSE", fmt::format("{} {}", field, why), field);
}

}  // namespace

cell::v1::RobotState ToProto(const RobotState& state) {
  cell::v1::RobotState out;
  out.set_sequence(state.sequence);
  *out.mutable_cell_time() = ToProtoDuration(state.time);
  for (int i = 0; i < kNumJoints; ++i) {
    out.add_joint_positions_deg(state.joints[i] * kRadToDeg);
    out.add_commanded_joint_positions_deg(state.commanded_joints[i] * kRadToDeg);
  }
  *out.mutable_base_wrist_pose() = ToProto(state.T_base_wrist);
  *out.mutable_base_tool_pose() = ToProto(state.T_base_tool);
  out.set_tcp_speed_mm_per_s(state.tcp_speed_mm_per_s);
  out.set_mode(ToProto(state.mode));
  out.mutable_faults()->set_protective_stop(state.faults.protective_stop);
  out.mutable_faults()->set_emergency_stop(state.faults.emergency_stop);
  out.mutable_faults()->set_link_lost(state.faults.link_lost);
  out.set_motion_id(state.motion_id);
  out.set_motion_status(ToProto(state.motion_status));
  return out;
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
    q[i] = degrees[i] / kRadToDeg;
  }
  return q;
}

}  // namespace cellsrv::api
