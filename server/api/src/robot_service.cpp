#include "cellsrv/api/robot_service.h"

#include <thread>

#include <fmt/format.h>

#include "cellsrv/api/convert_geometry.h"
#include "cellsrv/api/convert_robot.h"
#include "cellsrv/drivers/units.h"

namespace cellsrv::api {

void RobotServiceImpl::RegisterResults(OperationResults& results) {
  results.Register<MoveResult, cell::v1::MoveToResult>([](const MoveResult& move) {
    cell::v1::MoveToResult r;
    *r.mutable_final_state() = ToProto(move.final_state);
    r.set_position_error_mm(move.position_error_mm);
    return r;
  });
}

grpc::Status RobotServiceImpl::GetRobotState(grpc::ServerContext*,
                                             const cell::v1::GetRobotStateRequest*,
                                             cell::v1::GetRobotStateResponse* response) {
  return Handle("RobotService.GetRobotState", ctx_.gate, [&] {
    *response->mutable_state() = ToProto(ctx_.cell.robot_state());
    *response->mutable_settle_time() = ToProtoDuration(ctx_.cell.robot_settle_time());
  });
}

grpc::Status RobotServiceImpl::StreamRobotState(
    grpc::ServerContext* context, const cell::v1::StreamRobotStateRequest* request,
    grpc::ServerWriter<cell::v1::StreamRobotStateResponse>* writer) {
  return Handle("RobotService.StreamRobotState", ctx_.gate, [&] {
    if (request->decimation() < 0 || request->decimation() > 250) {
      throw Error(ErrorCode::kInvalidArgument, "INVALID_DECIMATION",
                  fmt::format("decimation must be 0 to 250, got {}", request->decimation()),
                  "decimation");
    }
    const auto decimation = static_cast<std::uint64_t>(std::max(1, request->decimation()));
    const std::int64_t limit = StreamLimit(request->max_messages());
    // Start with the latest cycle, then every cycle from the robot's history, so a slow
    // network write costs latency, not data (up to the history's 30 s).
    std::uint64_t last = ctx_.cell.robot_state().sequence;
    if (last > 0) --last;
    std::int64_t sent = 0;
    std::uint64_t dropped = 0;
    while (!context->IsCancelled()) {
      if (ctx_.cell.operations().shutting_down()) ThrowShuttingDown("the robot state stream");
      const auto states = ctx_.cell.RobotStatesSince(last);
      for (const auto& state : states) {
        if (last != 0 && state.sequence > last + 1) dropped += state.sequence - last - 1;
        last = state.sequence;
        if (state.sequence % decimation != 0) continue;
        cell::v1::StreamRobotStateResponse message;
        *message.mutable_state() = ToProto(state);
        message.set_dropped_cycles(dropped);
        dropped = 0;
        if (!writer->Write(message)) return;  // the client went away
        if (++sent == limit) return;
      }
      // Polled in wall time: waiting on a paused simulated clock would advance it.
      if (states.empty()) std::this_thread::sleep_for(std::chrono::milliseconds(2));
    }
  });
}

grpc::Status RobotServiceImpl::MoveTo(grpc::ServerContext* context,
                                      const cell::v1::MoveToRequest* request,
                                      cell::v1::MoveToResponse* response) {
  return Handle("RobotService.MoveTo", ctx_.gate, [&] {
    MoveRequest move;
    switch (request->target_case()) {
      case cell::v1::MoveToRequest::kJoints:
        move.target = JointsFromDegrees(request->joints().positions_deg(), "joints.positions_deg");
        break;
      case cell::v1::MoveToRequest::kBaseToolPose:
        move.target = FromProto(request->base_tool_pose(), "base_tool_pose");
        break;
      case cell::v1::MoveToRequest::TARGET_NOT_SET:
        throw Error(ErrorCode::kInvalidArgument, "REQUIRED_FIELD_MISSING",
                    "target is required: set joints or base_tool_pose", "target");
    }
    switch (request->kind()) {
      case cell::v1::MOTION_KIND_UNSPECIFIED:
      case cell::v1::MOTION_KIND_JOINT:
        move.linear = false;
        break;
      case cell::v1::MOTION_KIND_LINEAR:
        move.linear = true;
        break;
      default:
        throw Error(ErrorCode::kInvalidArgument, "INVALID_ENUM",
                    fmt::format("kind {} is not a MotionKind: use MOTION_KIND_JOINT (1) or "
                                "MOTION_KIND_LINEAR (2)",
                                static_cast<int>(request->kind())),
                    "kind");
    }
    if (request->speed_fraction() != 0.0) move.speed_fraction = request->speed_fraction();
    if (request->speed_mm_per_s() != 0.0) move.speed_mm_per_s = request->speed_mm_per_s();
    *response->mutable_operation() =
        ctx_.results.ToProto(ctx_.cell.StartMoveTo(move, CommandFrom(*context)));
  });
}

grpc::Status RobotServiceImpl::Jog(grpc::ServerContext* context,
                                   const cell::v1::JogRequest* request,
                                   cell::v1::JogResponse* response) {
  return Handle("RobotService.Jog", ctx_.gate, [&] {
    JogCommand jog;
    if (request->hold_ms() < 0 || request->hold_ms() > 1000) {
      throw Error(ErrorCode::kInvalidArgument, "INVALID_HOLD",
                  fmt::format("hold_ms must be 0 to 1000, got {}", request->hold_ms()), "hold_ms");
    }
    if (request->hold_ms() > 0) jog.hold = std::chrono::milliseconds(request->hold_ms());
    const bool twist_set = request->has_linear_velocity() || request->has_angular_velocity();
    switch (request->frame()) {
      case cell::v1::JOG_FRAME_JOINT:
        if (twist_set) {
          throw Error(ErrorCode::kInvalidArgument, "FIELD_NOT_APPLICABLE",
                      "a joint jog takes joint_speeds_deg_per_s, not linear or angular velocity",
                      request->has_linear_velocity() ? "linear_velocity" : "angular_velocity");
        }
        jog.frame = JogFrame::kJoint;
        jog.velocity =
            JointsFromDegrees(request->joint_speeds_deg_per_s(), "joint_speeds_deg_per_s");
        break;
      case cell::v1::JOG_FRAME_BASE:
      case cell::v1::JOG_FRAME_TOOL: {
        if (request->joint_speeds_deg_per_s_size() != 0) {
          throw Error(ErrorCode::kInvalidArgument, "FIELD_NOT_APPLICABLE",
                      "a Cartesian jog takes linear and angular velocity, not joint speeds",
                      "joint_speeds_deg_per_s");
        }
        jog.frame =
            request->frame() == cell::v1::JOG_FRAME_BASE ? JogFrame::kBase : JogFrame::kTool;
        const auto& v = request->linear_velocity();
        const auto& w = request->angular_velocity();
        jog.velocity << v.x_mm_per_s(), v.y_mm_per_s(), v.z_mm_per_s(),
            w.x_deg_per_s() * kRadPerDeg, w.y_deg_per_s() * kRadPerDeg,
            w.z_deg_per_s() * kRadPerDeg;
        if (!jog.velocity.head<3>().allFinite()) {
          throw Error(ErrorCode::kInvalidArgument, "INVALID_VELOCITY",
                      "linear_velocity must be finite", "linear_velocity");
        }
        if (!jog.velocity.tail<3>().allFinite()) {
          throw Error(ErrorCode::kInvalidArgument, "INVALID_VELOCITY",
                      "angular_velocity must be finite", "angular_velocity");
        }
        break;
      }
      case cell::v1::JOG_FRAME_UNSPECIFIED:
        throw Error(ErrorCode::kInvalidArgument, "REQUIRED_FIELD_MISSING",
                    "frame is required: JOG_FRAME_JOINT, JOG_FRAME_BASE or JOG_FRAME_TOOL",
                    "frame");
      default:
        throw Error(ErrorCode::kInvalidArgument, "INVALID_ENUM",
                    fmt::format("frame {} is not a JogFrame", static_cast<int>(request->frame())),
                    "frame");
    }
    *response->mutable_state() = ToProto(ctx_.cell.Jog(jog, CommandFrom(*context)));
  });
}

grpc::Status RobotServiceImpl::Stop(grpc::ServerContext*, const cell::v1::StopRequest*,
                                    cell::v1::StopResponse* response) {
  return Handle("RobotService.Stop", ctx_.gate, [&] {
    const StopResult result = ctx_.cell.Stop();
    *response->mutable_state() = ToProto(result.state);
    if (!result.cancelled_operation.empty()) {
      response->set_cancelled_operation("operations/" + result.cancelled_operation);
    }
  });
}

grpc::Status RobotServiceImpl::ResetProtectiveStop(
    grpc::ServerContext* context, const cell::v1::ResetProtectiveStopRequest*,
    cell::v1::ResetProtectiveStopResponse* response) {
  return Handle("RobotService.ResetProtectiveStop", ctx_.gate, [&] {
    *response->mutable_state() = ToProto(ctx_.cell.ResetProtectiveStop(CommandFrom(*context)));
  });
}

grpc::Status RobotServiceImpl::SetTool(grpc::ServerContext* context,
                                       const cell::v1::SetToolRequest* request,
                                       cell::v1::SetToolResponse* response) {
  return Handle("RobotService.SetTool", ctx_.gate, [&] {
    const Pose tool =
        FromProto(request->wrist_tool_pose(), "wrist_tool_pose", request->has_wrist_tool_pose());
    *response->mutable_state() = ToProto(ctx_.cell.SetTool(tool, CommandFrom(*context)));
  });
}

}  // namespace cellsrv::api
