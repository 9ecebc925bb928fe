#include "cellsrv/api/sim_service.h"

#include <cmath>
#include <limits>

#include <fmt/format.h>

#include "cellsrv/api/convert_geometry.h"
#include "cellsrv/api/convert_robot.h"
#include "cellsrv/drivers/units.h"

namespace cellsrv::api {

namespace {

cell::v1::SimClock ToProto(const sim::SimClock& clock) {
  cell::v1::SimClock out;
  *out.mutable_cell_time() = ToProtoDuration(clock.now());
  out.set_cycles(clock.cycles());
  const double factor = clock.real_time() ? clock.real_time_factor() : 0.0;
  out.set_free_running(std::isinf(factor));
  out.set_real_time_factor(std::isinf(factor) ? 0.0 : factor);
  return out;
}

}  // namespace

grpc::Status SimServiceImpl::GetRobotTruth(grpc::ServerContext*,
                                           const cell::v1::GetRobotTruthRequest*,
                                           cell::v1::GetRobotTruthResponse* response) {
  return Handle("SimService.GetRobotTruth", ctx_.gate, [&] {
    auto& robot = mock_.robot();
    // Truth and report of one cycle: read both while no cycle passes in between.
    RobotState reported;
    Pose wrist;
    Pose tool;
    do {
      reported = robot.ReadState();
      wrist = robot.Truth().T_base_wrist();
      tool = robot.Truth().T_base_tool();
    } while (robot.ReadState().sequence != reported.sequence);
    *response->mutable_cell_time() = ToProtoDuration(reported.time);
    *response->mutable_true_base_wrist_pose() = ToProto(wrist);
    *response->mutable_true_base_tool_pose() = ToProto(tool);
    *response->mutable_true_wrist_tool_pose() = ToProto(robot.Truth().physical_T_wrist_tool());
    *response->mutable_reported_state() = ToProto(reported);
    response->set_flange_position_error_mm(
        (wrist.position_mm - reported.T_base_wrist.position_mm).norm());
  });
}

grpc::Status SimServiceImpl::InjectRobotFault(grpc::ServerContext*,
                                              const cell::v1::InjectRobotFaultRequest* request,
                                              cell::v1::InjectRobotFaultResponse* response) {
  return Handle("SimService.InjectRobotFault", ctx_.gate, [&] {
    auto& robot = mock_.robot();
    switch (request->fault()) {
      case cell::v1::ROBOT_FAULT_PROTECTIVE_STOP:
        robot.TriggerProtectiveStop(request->reason().empty() ? "injected" : request->reason());
        break;
      case cell::v1::ROBOT_FAULT_EMERGENCY_STOP_PRESS:
        robot.PressEmergencyStop();
        break;
      case cell::v1::ROBOT_FAULT_EMERGENCY_STOP_RELEASE:
        robot.ReleaseEmergencyStop();
        break;
      case cell::v1::ROBOT_FAULT_LINK_LOSS:
        robot.SetLinkLost(true);
        break;
      case cell::v1::ROBOT_FAULT_LINK_RESTORE:
        robot.SetLinkLost(false);
        break;
      case cell::v1::ROBOT_FAULT_LATENCY_SPIKE:
        if (request->latency_ms() < 1 || request->latency_ms() > 10000) {
          throw Error(ErrorCode::kInvalidArgument, "INVALID_LATENCY",
                      fmt::format("latency_ms must be 1 to 10000, got {}", request->latency_ms()),
                      "latency_ms");
        }
        if (request->window_ms() < 1 || request->window_ms() > 600000) {
          throw Error(ErrorCode::kInvalidArgument, "INVALID_WINDOW",
                      fmt::format("window_ms must be 1 to 600000, got {}", request->window_ms()),
                      "window_ms");
        }
        robot.InjectLatencySpike(std::chrono::milliseconds(request->latency_ms()),
                                 std::chrono::milliseconds(request->window_ms()));
        break;
      case cell::v1::ROBOT_FAULT_UNSPECIFIED:
        throw Error(ErrorCode::kInvalidArgument, "REQUIRED_FIELD_MISSING", "fault is required",
                    "fault");
      default:
        throw Error(ErrorCode::kInvalidArgument, "INVALID_ENUM",
                    fmt::format("fault {} is not a RobotFault", static_cast<int>(request->fault())),
                    "fault");
    }
    *response->mutable_state() = ToProto(robot.ReadState());
  });
}

grpc::Status SimServiceImpl::GetSimClock(grpc::ServerContext*, const cell::v1::GetSimClockRequest*,
                                         cell::v1::GetSimClockResponse* response) {
  return Handle("SimService.GetSimClock", ctx_.gate,
                [&] { *response->mutable_clock() = ToProto(mock_.clock()); });
}

grpc::Status SimServiceImpl::SetSimClock(grpc::ServerContext*,
                                         const cell::v1::SetSimClockRequest* request,
                                         cell::v1::SetSimClockResponse* response) {
  return Handle("SimService.SetSimClock", ctx_.gate, [&] {
    const double factor = request->real_time_factor();
    if (!request->free_running() && factor != 0.0 && !(factor >= 0.01 && factor <= 1000.0)) {
      throw Error(ErrorCode::kInvalidArgument, "INVALID_FACTOR",
                  fmt::format("real_time_factor must be 0 (pause) or 0.01 to 1000, got {}", factor),
                  "real_time_factor");
    }
    auto& clock = mock_.clock();
    clock.StopRealTime();
    if (request->free_running()) {
      clock.StartRealTime(std::numeric_limits<double>::infinity());
    } else if (factor > 0.0) {
      clock.StartRealTime(factor);
    }
    *response->mutable_clock() = ToProto(clock);
  });
}

grpc::Status SimServiceImpl::StepSimClock(grpc::ServerContext*,
                                          const cell::v1::StepSimClockRequest* request,
                                          cell::v1::StepSimClockResponse* response) {
  return Handle("SimService.StepSimClock", ctx_.gate, [&] {
    if (request->cycles() < 1 || request->cycles() > 1000000) {
      throw Error(ErrorCode::kInvalidArgument, "INVALID_CYCLES",
                  fmt::format("cycles must be 1 to 1000000, got {}", request->cycles()), "cycles");
    }
    auto& clock = mock_.clock();
    if (clock.real_time()) {
      throw Error(ErrorCode::kFailedPrecondition, "CLOCK_RUNNING",
                  "the simulated clock is running; pause it (SetSimClock 0) before stepping");
    }
    clock.StepCycles(request->cycles());
    *response->mutable_clock() = ToProto(clock);
  });
}

grpc::Status SimServiceImpl::GetSensorTruth(grpc::ServerContext*,
                                            const cell::v1::GetSensorTruthRequest*,
                                            cell::v1::GetSensorTruthResponse* response) {
  return Handle("SimService.GetSensorTruth", ctx_.gate, [&] {
    const auto truth = mock_.Truth();
    *response->mutable_world_base_pose() = ToProto(Pose::FromIsometry(truth.T_world_base()));
    *response->mutable_true_wrist_laser_pose() = ToProto(Pose::FromIsometry(truth.T_wrist_laser()));
    *response->mutable_true_wrist_tool_pose() = ToProto(Pose::FromIsometry(truth.T_wrist_tool()));
    *response->mutable_true_world_laser_pose() =
        ToProto(Pose::FromIsometry(truth.T_world_laser_now()));
    *response->mutable_true_world_tool_pose() =
        ToProto(Pose::FromIsometry(truth.T_world_tool_now()));
    for (sim::SimCamera* camera : mock_.cameras()) {
      auto* c = response->add_cameras();
      c->set_camera_id(camera->id());
      *c->mutable_world_camera_pose() =
          ToProto(Pose::FromIsometry(truth.T_world_camera(camera->id())));
      const sim::PinholeCamera k = truth.camera_intrinsics(camera->id());
      auto* in = c->mutable_intrinsics();
      in->set_width_px(k.width);
      in->set_height_px(k.height);
      in->set_fx_px(k.fx);
      in->set_fy_px(k.fy);
      in->set_cx_px(k.cx);
      in->set_cy_px(k.cy);
      in->set_k1(k.k1);
      in->set_k2(k.k2);
      in->set_k3(k.k3);
    }
    *response->mutable_world_part_pose() = ToProto(Pose::FromIsometry(truth.T_world_part()));
    *response->mutable_ball_center() = ToProtoVector(truth.ball_center_world_mm());
    response->set_ball_diameter_mm(truth.ball_diameter_mm());
  });
}

grpc::Status SimServiceImpl::GetFeatureCurve(grpc::ServerContext*,
                                             const cell::v1::GetFeatureCurveRequest*,
                                             cell::v1::GetFeatureCurveResponse* response) {
  return Handle("SimService.GetFeatureCurve", ctx_.gate, [&] {
    const auto truth = mock_.Truth();
    for (const auto& curve : truth.feature_curves_part()) {
      *response->add_part_curves() = ToProtoPolyline(curve);
    }
    for (const auto& curve : truth.feature_curves_world()) {
      *response->add_world_curves() = ToProtoPolyline(curve);
    }
    *response->mutable_world_part_pose() = ToProto(Pose::FromIsometry(truth.T_world_part()));
  });
}

grpc::Status SimServiceImpl::PlacePart(grpc::ServerContext*,
                                       const cell::v1::PlacePartRequest* request,
                                       cell::v1::PlacePartResponse* response) {
  return Handle("SimService.PlacePart", ctx_.gate, [&] {
    switch (request->placement_case()) {
      case cell::v1::PlacePartRequest::kWorldPartPose:
        mock_.PlacePart(FromProto(request->world_part_pose(), "world_part_pose").ToIsometry());
        break;
      case cell::v1::PlacePartRequest::kRandomSeed:
        mock_.PlacePartRandomly(request->random_seed());
        break;
      case cell::v1::PlacePartRequest::PLACEMENT_NOT_SET:
        throw Error(ErrorCode::kInvalidArgument, "REQUIRED_FIELD_MISSING",
                    "placement is required: set world_part_pose or random_seed", "placement");
    }
    *response->mutable_world_part_pose() =
        ToProto(Pose::FromIsometry(mock_.Truth().T_world_part()));
  });
}

grpc::Status SimServiceImpl::InjectScannerFault(grpc::ServerContext*,
                                                const cell::v1::InjectScannerFaultRequest* request,
                                                cell::v1::InjectScannerFaultResponse*) {
  return Handle("SimService.InjectScannerFault", ctx_.gate, [&] {
    switch (request->fault()) {
      case cell::v1::SCANNER_FAULT_DISCONNECT:
        mock_.SetScannerDisconnected(true);
        break;
      case cell::v1::SCANNER_FAULT_RECONNECT: {
        mock_.SetScannerDisconnected(false);
        // Plugged back: reset and reactivate, as a technician would after reconnecting.
        auto& scanner = mock_.scanner();
        if (scanner.state() == Lifecycle::kFault) scanner.Reset();
        if (scanner.state() == Lifecycle::kInactive) scanner.Activate();
        break;
      }
      case cell::v1::SCANNER_FAULT_DROPOUT_BURST:
        if (request->duration_ms() < 1 || request->duration_ms() > 600000) {
          throw Error(
              ErrorCode::kInvalidArgument, "INVALID_DURATION",
              fmt::format("duration_ms must be 1 to 600000, got {}", request->duration_ms()),
              "duration_ms");
        }
        mock_.InjectScannerDropoutBurst(std::chrono::milliseconds(request->duration_ms()));
        break;
      case cell::v1::SCANNER_FAULT_NOISE_LEVEL:
        if (!std::isfinite(request->noise_sigma_mm()) || request->noise_sigma_mm() > 10.0) {
          throw Error(ErrorCode::kInvalidArgument, "INVALID_NOISE",
                      fmt::format("noise_sigma_mm must be at most 10 (negative restores the "
                                  "configured noise), got {}",
                                  request->noise_sigma_mm()),
                      "noise_sigma_mm");
        }
        mock_.SetScannerNoiseSigma(request->noise_sigma_mm());
        break;
      case cell::v1::SCANNER_FAULT_UNSPECIFIED:
        throw Error(ErrorCode::kInvalidArgument, "REQUIRED_FIELD_MISSING", "fault is required",
                    "fault");
      default:
        throw Error(
            ErrorCode::kInvalidArgument, "INVALID_ENUM",
            fmt::format("fault {} is not a ScannerFault", static_cast<int>(request->fault())),
            "fault");
    }
  });
}

grpc::Status SimServiceImpl::CrashTool(grpc::ServerContext*,
                                       const cell::v1::CrashToolRequest* request,
                                       cell::v1::CrashToolResponse* response) {
  return Handle("SimService.CrashTool", ctx_.gate, [&] {
    const auto& o = request->tip_offset_mm();
    const Eigen::Vector3d offset(o.x_mm(), o.y_mm(), o.z_mm());
    if (!offset.allFinite() || offset.norm() > 50.0) {
      throw Error(ErrorCode::kInvalidArgument, "INVALID_OFFSET",
                  fmt::format("tip_offset_mm must be finite and at most 50 mm long, got ({}, {}, "
                              "{})",
                              offset.x(), offset.y(), offset.z()),
                  "tip_offset_mm");
    }
    if (!(std::abs(request->bend_deg()) <= 10.0)) {
      throw Error(ErrorCode::kInvalidArgument, "INVALID_BEND",
                  fmt::format("bend_deg must be -10 to 10, got {}", request->bend_deg()),
                  "bend_deg");
    }
    auto& robot = mock_.robot();
    const Pose before = robot.Truth().physical_T_wrist_tool();
    const Eigen::Isometry3d bent =
        Eigen::Translation3d(offset) *
        Eigen::AngleAxisd(DegToRad(request->bend_deg()), Eigen::Vector3d::UnitX()) *
        before.ToIsometry();
    robot.CrashTool(Pose::FromIsometry(bent));
    *response->mutable_previous_true_wrist_tool_pose() = ToProto(before);
    *response->mutable_true_wrist_tool_pose() = ToProto(robot.Truth().physical_T_wrist_tool());
  });
}

grpc::Status SimServiceImpl::GetScanTruth(grpc::ServerContext*,
                                          const cell::v1::GetScanTruthRequest* request,
                                          cell::v1::GetScanTruthResponse* response) {
  return Handle("SimService.GetScanTruth", ctx_.gate, [&] {
    const std::uint64_t first = request->first_sequence();
    const std::uint64_t last = request->last_sequence();
    if (first < 1) {
      throw Error(ErrorCode::kInvalidArgument, "INVALID_SEQUENCE",
                  "first_sequence must be at least 1", "first_sequence");
    }
    if (last < first || last - first > 100000) {
      throw Error(ErrorCode::kInvalidArgument, "INVALID_SEQUENCE",
                  fmt::format("last_sequence must be in [first_sequence, first_sequence + "
                              "100000], got {} for first_sequence {}",
                              last, first),
                  "last_sequence");
    }
    const auto truth = mock_.Truth();
    for (std::uint64_t s = first; s <= last; ++s) {
      const auto wrist = truth.T_base_wrist_at_trigger(s);
      if (!wrist) continue;
      cell::v1::ScanTruth* t = response->add_truths();
      t->set_sequence(s);
      *t->mutable_true_base_wrist_pose() = ToProto(Pose::FromIsometry(*wrist));
      *t->mutable_true_base_laser_pose() =
          ToProto(Pose::FromIsometry(*wrist * truth.T_wrist_laser()));
    }
  });
}

ApiServer::ServiceFactory SimServiceFactory(sim::MockCell& mock) {
  return [&mock](const ServiceContext& context) -> std::unique_ptr<grpc::Service> {
    return std::make_unique<SimServiceImpl>(mock, context);
  };
}

}  // namespace cellsrv::api
