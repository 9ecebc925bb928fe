#include "server/api/services.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <regex>

#include <fmt/format.h>
#include <google/protobuf/util/time_util.h>

#include <thread>

#include <opencv2/imgcodecs.hpp>

#include "cellsrv/drivers/sim/mock_cell.h"
#include "server/api/convert.h"
#include "server/api/status.h"

namespace cellsrv::api {

namespace {

using std::chrono::steady_clock;

constexpr auto kDefaultWait = std::chrono::seconds(60);
constexpr auto kMaxWait = std::chrono::seconds(600);
// How often a blocked call wakes to notice that its client went away.
constexpr auto kPollClient = std::chrono::milliseconds(100);

struct OperationFilter {
  std::optional<bool> done;
  std::optional<std::string> kind;

  bool Matches(const OperationSnapshot& op) const {
    return (!done || op.done == *done) && (!kind || op.kind == *kind);
  }
};

// The AIP-160 subset documented on ListOperationsRequest.filter.
OperationFilter ParseFilter(const std::string& text) {
  OperationFilter filter;
  if (text.find_first_not_of(" \t") == std::string::npos) return filter;
  static const std::regex kTerm(R"re(\s*(done|kind)\s*=\s*(true|false|"([a-z0-9_]*)")\s*)re");
  static const std::regex kAnd(R"(\s+AND\s+)");
  std::sregex_token_iterator it(text.begin(), text.end(), kAnd, -1), end;
  for (; it != end; ++it) {
    const std::string term = *it;
    std::smatch m;
    const bool ok =
        std::regex_match(term, m, kTerm) && (m[1] == "done" ? !m[3].matched : m[3].matched);
    if (!ok) {
      throw Error(ErrorCode::kInvalidArgument, "INVALID_FILTER",
                  fmt::format("filter term '{}' is not understood; use done = true|false or "
                              "kind = \"name\", joined by AND",
                              term),
                  "filter");
    }
    if (m[1] == "done") {
      filter.done = m[2] == "true";
    } else {
      filter.kind = m[3].str();
    }
  }
  return filter;
}

steady_clock::time_point WaitDeadline(const cell::v1::WaitOperationRequest& request) {
  std::chrono::milliseconds timeout = kDefaultWait;
  if (request.has_timeout()) {
    const auto ms = google::protobuf::util::TimeUtil::DurationToMilliseconds(request.timeout());
    if (ms < 0) {
      throw Error(ErrorCode::kInvalidArgument, "INVALID_TIMEOUT",
                  fmt::format("timeout must not be negative, got {} ms", ms), "timeout");
    }
    if (ms > std::chrono::duration_cast<std::chrono::milliseconds>(kMaxWait).count()) {
      throw Error(ErrorCode::kInvalidArgument, "INVALID_TIMEOUT",
                  fmt::format("timeout must be at most 600 s, got {} ms", ms), "timeout");
    }
    if (ms > 0) timeout = std::chrono::milliseconds(ms);
  }
  return steady_clock::now() + timeout;
}

// Validates a stream request's `decimation` (0 to `max_decimation`; 0 and 1 send every item)
// and `max_messages` (0: unlimited); returns the decimation to apply (>= 1).
std::uint64_t StreamDecimation(int decimation, int max_decimation, int max_messages) {
  if (decimation < 0 || decimation > max_decimation) {
    throw Error(ErrorCode::kInvalidArgument, "INVALID_DECIMATION",
                fmt::format("decimation must be 0 to {}, got {}", max_decimation, decimation),
                "decimation");
  }
  if (max_messages < 0) {
    throw Error(ErrorCode::kInvalidArgument, "INVALID_MAX_MESSAGES",
                fmt::format("max_messages must not be negative, got {}", max_messages),
                "max_messages");
  }
  return static_cast<std::uint64_t>(std::max(1, decimation));
}

}  // namespace

grpc::Status CellServiceImpl::GetCellInfo(grpc::ServerContext*, const cell::v1::GetCellInfoRequest*,
                                          cell::v1::GetCellInfoResponse* response) {
  return Handle("CellService.GetCellInfo", gate_, [&] {
    auto* info = response->mutable_info();
    info->set_server_version(Cell::version());
    info->set_cell_kind(ToProto(cell_.kind()));
    info->set_database_path(cell_.database_path());
    info->set_database_schema_version(cell_.database_schema_version());
    *info->mutable_start_time() = ToProto(cell_.start_time());
    for (const auto& d : cell_.Drivers()) *info->add_drivers() = ToProto(d);
  });
}

grpc::Status CellServiceImpl::GetCellState(grpc::ServerContext*,
                                           const cell::v1::GetCellStateRequest*,
                                           cell::v1::GetCellStateResponse* response) {
  return Handle("CellService.GetCellState", gate_, [&] {
    const CellStatus status = cell_.Status();
    auto* state = response->mutable_state();
    state->set_mode(ToProto(status.mode));
    for (const auto& d : cell_.Drivers()) *state->add_drivers() = ToProto(d);
    for (const auto& id : status.running_operations) {
      state->add_running_operations("operations/" + id);
    }
    if (!status.motion_operation.empty()) {
      state->set_motion_operation("operations/" + status.motion_operation);
    }
  });
}

grpc::Status CellServiceImpl::BackupDatabase(grpc::ServerContext*,
                                             const cell::v1::BackupDatabaseRequest* request,
                                             cell::v1::BackupDatabaseResponse* response) {
  return Handle("CellService.BackupDatabase", gate_, [&] {
    *response->mutable_operation() = ToProto(cell_.StartBackup(request->backup_id()));
  });
}

grpc::Status CellServiceImpl::GetRobotState(grpc::ServerContext*,
                                            const cell::v1::GetRobotStateRequest*,
                                            cell::v1::GetRobotStateResponse* response) {
  return Handle("CellService.GetRobotState", gate_,
                [&] { *response->mutable_state() = ToProto(cell_.robot().ReadState()); });
}

grpc::Status CellServiceImpl::StreamRobotState(
    grpc::ServerContext* context, const cell::v1::StreamRobotStateRequest* request,
    grpc::ServerWriter<cell::v1::StreamRobotStateResponse>* writer) {
  return Handle("CellService.StreamRobotState", gate_, [&] {
    const std::uint64_t decimation =
        StreamDecimation(request->decimation(), 250, request->max_messages());
    Robot& robot = cell_.robot();
    // Start with the latest cycle, then every cycle from the robot's history, so a slow
    // network write costs latency, not data (up to the history's 30 s).
    std::uint64_t last = robot.ReadState().sequence;
    if (last > 0) --last;
    std::int64_t sent = 0;
    std::uint64_t dropped = 0;
    while (!context->IsCancelled() && !cell_.operations().shutting_down()) {
      const auto states = robot.ReadStatesSince(last);
      for (const auto& state : states) {
        if (last != 0 && state.sequence > last + 1) dropped += state.sequence - last - 1;
        last = state.sequence;
        if (state.sequence % decimation != 0) continue;
        cell::v1::StreamRobotStateResponse message;
        *message.mutable_state() = ToProto(state);
        message.set_dropped_cycles(dropped);
        dropped = 0;
        if (!writer->Write(message)) return;  // the client went away
        if (++sent == request->max_messages()) return;
      }
      // Polled in wall time: waiting on a paused simulated clock would advance it.
      if (states.empty()) std::this_thread::sleep_for(std::chrono::milliseconds(2));
    }
  });
}

grpc::Status CellServiceImpl::MoveTo(grpc::ServerContext*, const cell::v1::MoveToRequest* request,
                                     cell::v1::MoveToResponse* response) {
  return Handle("CellService.MoveTo", gate_, [&] {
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
    move.linear = request->kind() == cell::v1::MOTION_KIND_LINEAR;
    if (request->speed_fraction() != 0.0) move.speed_fraction = request->speed_fraction();
    if (request->speed_mm_per_s() != 0.0) move.speed_mm_per_s = request->speed_mm_per_s();
    *response->mutable_operation() = ToProto(cell_.StartMoveTo(move));
  });
}

grpc::Status CellServiceImpl::Jog(grpc::ServerContext*, const cell::v1::JogRequest* request,
                                  cell::v1::JogResponse* response) {
  return Handle("CellService.Jog", gate_, [&] {
    constexpr double kDegToRad = M_PI / 180.0;
    JogCommand command;
    if (request->hold_ms() < 0 || request->hold_ms() > 1000) {
      throw Error(ErrorCode::kInvalidArgument, "INVALID_HOLD",
                  fmt::format("hold_ms must be 0 to 1000, got {}", request->hold_ms()), "hold_ms");
    }
    if (request->hold_ms() > 0) command.hold = std::chrono::milliseconds(request->hold_ms());
    switch (request->frame()) {
      case cell::v1::JOG_FRAME_JOINT:
        command.frame = JogFrame::kJoint;
        command.velocity =
            JointsFromDegrees(request->joint_speeds_deg_per_s(), "joint_speeds_deg_per_s");
        break;
      case cell::v1::JOG_FRAME_BASE:
      case cell::v1::JOG_FRAME_TOOL: {
        command.frame =
            request->frame() == cell::v1::JOG_FRAME_BASE ? JogFrame::kBase : JogFrame::kTool;
        const auto& v = request->linear_velocity();
        const auto& w = request->angular_velocity();
        command.velocity << v.x_mm_per_s(), v.y_mm_per_s(), v.z_mm_per_s(),
            w.x_deg_per_s() * kDegToRad, w.y_deg_per_s() * kDegToRad, w.z_deg_per_s() * kDegToRad;
        if (!command.velocity.allFinite()) {
          throw Error(ErrorCode::kInvalidArgument, "INVALID_VELOCITY",
                      "linear_velocity and angular_velocity must be finite", "linear_velocity");
        }
        break;
      }
      default:
        throw Error(ErrorCode::kInvalidArgument, "REQUIRED_FIELD_MISSING",
                    "frame is required: JOG_FRAME_JOINT, JOG_FRAME_BASE or JOG_FRAME_TOOL",
                    "frame");
    }
    *response->mutable_state() = ToProto(cell_.Jog(command));
  });
}

grpc::Status CellServiceImpl::Stop(grpc::ServerContext*, const cell::v1::StopRequest*,
                                   cell::v1::StopResponse* response) {
  return Handle("CellService.Stop", gate_, [&] {
    const StopResult result = cell_.Stop();
    *response->mutable_state() = ToProto(result.state);
    if (!result.cancelled_operation.empty()) {
      response->set_cancelled_operation("operations/" + result.cancelled_operation);
    }
  });
}

grpc::Status CellServiceImpl::ResetProtectiveStop(grpc::ServerContext*,
                                                  const cell::v1::ResetProtectiveStopRequest*,
                                                  cell::v1::ResetProtectiveStopResponse* response) {
  return Handle("CellService.ResetProtectiveStop", gate_,
                [&] { *response->mutable_state() = ToProto(cell_.ResetProtectiveStop()); });
}

grpc::Status CellServiceImpl::SetTool(grpc::ServerContext*, const cell::v1::SetToolRequest* request,
                                      cell::v1::SetToolResponse* response) {
  return Handle("CellService.SetTool", gate_, [&] {
    const Pose tool =
        FromProto(request->wrist_tool_pose(), "wrist_tool_pose", request->has_wrist_tool_pose());
    *response->mutable_state() = ToProto(cell_.SetTool(tool));
  });
}

grpc::Status CellServiceImpl::GetLatestProfile(grpc::ServerContext*,
                                               const cell::v1::GetLatestProfileRequest*,
                                               cell::v1::GetLatestProfileResponse* response) {
  return Handle("CellService.GetLatestProfile", gate_, [&] {
    ProfileScanner& scanner = cell_.hardware().scanner();
    const Profile profile = scanner.LatestProfile();
    if (profile.sequence == 0) {
      throw Error(ErrorCode::kNotFound, "NO_PROFILE",
                  "the scanner has not exposed a profile yet; start it (StartProfileScanner) or "
                  "trigger one (TriggerProfile)");
    }
    *response->mutable_profile() = ToProto(profile);
    response->set_mode(ToProto(scanner.mode()));
  });
}

grpc::Status CellServiceImpl::StreamProfiles(
    grpc::ServerContext* context, const cell::v1::StreamProfilesRequest* request,
    grpc::ServerWriter<cell::v1::StreamProfilesResponse>* writer) {
  return Handle("CellService.StreamProfiles", gate_, [&] {
    const std::uint64_t decimation =
        StreamDecimation(request->decimation(), 10000, request->max_messages());
    ProfileScanner& scanner = cell_.hardware().scanner();
    // An operator view: polls the latest profile (in wall time, as StreamRobotState) and sends
    // each new one that passes the decimation; never consumes the scanner's buffer, so it does
    // not take profiles away from the procedures that read them.
    std::uint64_t last = scanner.LatestProfile().sequence;
    std::uint64_t last_sent = last;
    std::int64_t sent = 0;
    while (!context->IsCancelled() && !cell_.operations().shutting_down()) {
      const Profile profile = scanner.LatestProfile();
      if (profile.sequence == last) {
        std::this_thread::sleep_for(std::chrono::milliseconds(1));
        continue;
      }
      last = profile.sequence;
      if (profile.sequence % decimation != 0) continue;
      cell::v1::StreamProfilesResponse message;
      *message.mutable_profile() = ToProto(profile);
      const std::uint64_t expected = last_sent / decimation + 1;
      const std::uint64_t got = profile.sequence / decimation;
      message.set_skipped_profiles(last_sent == 0 || got <= expected ? 0 : got - expected);
      last_sent = profile.sequence;
      if (!writer->Write(message)) return;  // the client went away
      if (++sent == request->max_messages()) return;
    }
  });
}

grpc::Status CellServiceImpl::StartProfileScanner(
    grpc::ServerContext*, const cell::v1::StartProfileScannerRequest* request,
    cell::v1::StartProfileScannerResponse* response) {
  return Handle("CellService.StartProfileScanner", gate_, [&] {
    ProfileScanner& scanner = cell_.hardware().scanner();
    const double rate = request->rate_hz();
    const double max_rate = scanner.info().max_rate_hz;
    if (!std::isfinite(rate) || rate <= 0.0 || rate > max_rate) {
      throw Error(
          ErrorCode::kInvalidArgument, "INVALID_RATE",
          fmt::format("rate_hz must be greater than 0 and at most {}, got {}", max_rate, rate),
          "rate_hz");
    }
    if (scanner.mode() == ScannerMode::kFreeRunning) {
      throw Error(ErrorCode::kFailedPrecondition, "SCANNER_RUNNING",
                  "the scanner is free-running already; stop it (StopProfileScanner) first");
    }
    scanner.StartFreeRunning(rate);
    response->set_mode(ToProto(scanner.mode()));
  });
}

grpc::Status CellServiceImpl::StopProfileScanner(grpc::ServerContext*,
                                                 const cell::v1::StopProfileScannerRequest*,
                                                 cell::v1::StopProfileScannerResponse* response) {
  return Handle("CellService.StopProfileScanner", gate_, [&] {
    ProfileScanner& scanner = cell_.hardware().scanner();
    scanner.StopFreeRunning();
    response->set_mode(ToProto(scanner.mode()));
  });
}

grpc::Status CellServiceImpl::TriggerProfile(grpc::ServerContext*,
                                             const cell::v1::TriggerProfileRequest*,
                                             cell::v1::TriggerProfileResponse* response) {
  return Handle("CellService.TriggerProfile", gate_, [&] {
    ProfileScanner& scanner = cell_.hardware().scanner();
    if (scanner.mode() == ScannerMode::kFreeRunning) {
      throw Error(ErrorCode::kFailedPrecondition, "SCANNER_RUNNING",
                  "the scanner is free-running; stop it (StopProfileScanner) before triggering");
    }
    *response->mutable_profile() = ToProto(scanner.Snapshot());
  });
}

grpc::Status CellServiceImpl::GetCameraImage(grpc::ServerContext*,
                                             const cell::v1::GetCameraImageRequest* request,
                                             cell::v1::GetCameraImageResponse* response) {
  return Handle("CellService.GetCameraImage", gate_, [&] {
    if (request->camera_id().empty()) ThrowRequired("camera_id");
    Camera& camera = cell_.hardware().camera(request->camera_id());
    const CameraFrame frame = camera.Grab();
    std::vector<unsigned char> png;
    if (frame.image.empty() || !cv::imencode(".png", frame.image, png)) {
      throw Error(
          ErrorCode::kInternal, "ENCODING_FAILED",
          fmt::format("camera '{}': the frame could not be encoded as PNG", request->camera_id()));
    }
    response->set_camera_id(request->camera_id());
    response->set_png_data(png.data(), png.size());
    response->set_width_px(frame.image.cols);
    response->set_height_px(frame.image.rows);
    *response->mutable_cell_time() = ToProtoDuration(frame.time);
    response->set_sequence(frame.sequence);
  });
}

grpc::Status OperationsServiceImpl::GetOperation(grpc::ServerContext*,
                                                 const cell::v1::GetOperationRequest* request,
                                                 cell::v1::GetOperationResponse* response) {
  return Handle("OperationsService.GetOperation", gate_, [&] {
    const auto id = ParseResourceName(request->name(), "operations", "name");
    *response->mutable_operation() = ToProto(cell_.operations().Get(id));
  });
}

grpc::Status OperationsServiceImpl::ListOperations(grpc::ServerContext*,
                                                   const cell::v1::ListOperationsRequest* request,
                                                   cell::v1::ListOperationsResponse* response) {
  return Handle("OperationsService.ListOperations", gate_, [&] {
    if (request->page_size() < 0) {
      throw Error(ErrorCode::kInvalidArgument, "INVALID_PAGE_SIZE",
                  fmt::format("page_size must not be negative, got {}", request->page_size()),
                  "page_size");
    }
    const int page_size = request->page_size() == 0 ? 100 : std::min(request->page_size(), 1000);
    const OperationFilter filter = ParseFilter(request->filter());
    const auto all = cell_.operations().List();  // newest first
    auto it = all.begin();
    if (!request->page_token().empty()) {
      // The token is the id of the last operation of the previous page.
      it = std::find_if(all.begin(), all.end(), [&](const OperationSnapshot& op) {
        return op.id == request->page_token();
      });
      if (it == all.end()) {
        throw Error(ErrorCode::kInvalidArgument, "INVALID_PAGE_TOKEN",
                    "page_token is not from a previous ListOperations call, or has expired",
                    "page_token");
      }
      ++it;
    }
    for (; it != all.end(); ++it) {
      if (!filter.Matches(*it)) continue;
      if (response->operations_size() == page_size) {
        response->set_next_page_token(response->operations().rbegin()->name().substr(11));
        break;
      }
      *response->add_operations() = ToProto(*it);
    }
  });
}

grpc::Status OperationsServiceImpl::CancelOperation(grpc::ServerContext*,
                                                    const cell::v1::CancelOperationRequest* request,
                                                    cell::v1::CancelOperationResponse* response) {
  return Handle("OperationsService.CancelOperation", gate_, [&] {
    const auto id = ParseResourceName(request->name(), "operations", "name");
    *response->mutable_operation() = ToProto(cell_.operations().Cancel(id));
  });
}

grpc::Status OperationsServiceImpl::WaitOperation(grpc::ServerContext* context,
                                                  const cell::v1::WaitOperationRequest* request,
                                                  cell::v1::WaitOperationResponse* response) {
  return Handle("OperationsService.WaitOperation", gate_, [&] {
    const auto id = ParseResourceName(request->name(), "operations", "name");
    const auto deadline = WaitDeadline(*request);
    auto& ops = cell_.operations();
    OperationSnapshot op = ops.Get(id);
    while (!op.done && !context->IsCancelled() && !ops.shutting_down() &&
           steady_clock::now() < deadline) {
      op = ops.WaitDone(id, std::min(deadline, steady_clock::now() + kPollClient));
    }
    if (context->IsCancelled()) {
      throw Error(ErrorCode::kCancelled, "CLIENT_CANCELLED", "the client cancelled the wait");
    }
    *response->mutable_operation() = ToProto(op);
  });
}

grpc::Status OperationsServiceImpl::WatchOperation(
    grpc::ServerContext* context, const cell::v1::WatchOperationRequest* request,
    grpc::ServerWriter<cell::v1::WatchOperationResponse>* writer) {
  return Handle("OperationsService.WatchOperation", gate_, [&] {
    const auto id = ParseResourceName(request->name(), "operations", "name");
    auto& ops = cell_.operations();
    OperationSnapshot op = ops.Get(id);
    std::uint64_t sent_version = 0;
    while (!context->IsCancelled()) {
      if (op.version != sent_version) {
        cell::v1::WatchOperationResponse message;
        *message.mutable_operation() = ToProto(op);
        if (!writer->Write(message)) return;  // the client went away
        sent_version = op.version;
      }
      if (op.done) return;
      if (ops.shutting_down()) {
        throw Error(ErrorCode::kUnavailable, "SHUTTING_DOWN",
                    "the server is shutting down; watch again after it restarts");
      }
      op = ops.WaitForChange(id, sent_version, steady_clock::now() + kPollClient);
    }
  });
}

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
  return Handle("SimService.GetRobotTruth", gate_, [&] {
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
  return Handle("SimService.InjectRobotFault", gate_, [&] {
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
      default:
        throw Error(ErrorCode::kInvalidArgument, "REQUIRED_FIELD_MISSING", "fault is required",
                    "fault");
    }
    *response->mutable_state() = ToProto(robot.ReadState());
  });
}

grpc::Status SimServiceImpl::GetSimClock(grpc::ServerContext*, const cell::v1::GetSimClockRequest*,
                                         cell::v1::GetSimClockResponse* response) {
  return Handle("SimService.GetSimClock", gate_,
                [&] { *response->mutable_clock() = ToProto(mock_.clock()); });
}

grpc::Status SimServiceImpl::SetSimClock(grpc::ServerContext*,
                                         const cell::v1::SetSimClockRequest* request,
                                         cell::v1::SetSimClockResponse* response) {
  return Handle("SimService.SetSimClock", gate_, [&] {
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
  return Handle("SimService.StepSimClock", gate_, [&] {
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

namespace {

cell::v1::Polyline ToProtoPolyline(const std::vector<Eigen::Vector3d>& points) {
  cell::v1::Polyline out;
  for (const auto& p : points) *out.add_points() = ToProtoVector(p);
  return out;
}

}  // namespace

grpc::Status SimServiceImpl::GetSensorTruth(grpc::ServerContext*,
                                            const cell::v1::GetSensorTruthRequest*,
                                            cell::v1::GetSensorTruthResponse* response) {
  return Handle("SimService.GetSensorTruth", gate_, [&] {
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
  return Handle("SimService.GetFeatureCurve", gate_, [&] {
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
  return Handle("SimService.PlacePart", gate_, [&] {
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
  return Handle("SimService.InjectScannerFault", gate_, [&] {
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
      default:
        throw Error(ErrorCode::kInvalidArgument, "REQUIRED_FIELD_MISSING", "fault is required",
                    "fault");
    }
  });
}

}  // namespace cellsrv::api
