// cellctl: command-line client of the cell server.
//
//   cellctl [--address host:port] [--json] [--timeout-s N] <command>
//   commands: info | state | health | backup [--id ID] |
//             ops list [--filter F] [--page-size N] | ops get NAME | ops wait NAME [--for-s N] |
//             ops watch NAME | ops cancel NAME |
//             robot state | robot stream [--count N] [--decimation D] |
//             robot move (--joints-deg J1,..,J6 | --pose X,Y,Z,QW,QX,QY,QZ) [--linear]
//                        [--speed-mm-per-s V] [--speed-fraction F] [--no-wait] |
//             robot jog --frame base|tool|joint --axis x|y|z|rx|ry|rz|j1..j6 --speed V
//                       [--hold-ms N] |
//             robot stop | robot reset | robot tool --pose X,Y,Z,QW,QX,QY,QZ |
//             sim truth | sim fault KIND [--latency-ms N --window-ms N] |
//             sim clock [--factor F | --pause | --free-running] | sim step --cycles N |
//             sim sensors | sim place-part [--seed N | --pose X,Y,Z,QW,QX,QY,QZ] |
//             sim scanner-fault disconnect|reconnect|dropout|noise [--duration-ms N]
//                               [--sigma-mm S] |
//             scanner profile [--json] | scanner start --rate-hz N | scanner stop |
//             scanner trigger | camera snapshot --id ID --out FILE.png
//
// Exit status: 0 on success, 1 when the server answered with an error (printed to stderr with its
// code, reason and field), 2 on bad usage, 3 when the server cannot be reached.

#include <chrono>
#include <cmath>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <map>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include <google/protobuf/util/json_util.h>
#include <google/protobuf/util/time_util.h>
#include <grpcpp/grpcpp.h>
#include <CLI/CLI.hpp>

#include "cell/v1/cell_service.grpc.pb.h"
#include "cell/v1/operation.grpc.pb.h"
#include "cell/v1/sim_service.grpc.pb.h"
#include "google/rpc/error_details.pb.h"
#include "google/rpc/status.pb.h"
#include "grpc/health/v1/health.grpc.pb.h"

namespace {

using google::protobuf::util::TimeUtil;

struct Options {
  std::string address = "127.0.0.1:50051";
  bool json = false;
  double timeout_s = 10.0;
};

const char* CodeName(grpc::StatusCode code) {
  static const char* kNames[] = {"OK",
                                 "CANCELLED",
                                 "UNKNOWN",
                                 "INVALID_ARGUMENT",
                                 "DEADLINE_EXCEEDED",
                                 "NOT_FOUND",
                                 "ALREADY_EXISTS",
                                 "PERMISSION_DENIED",
                                 "RESOURCE_EXHAUSTED",
                                 "FAILED_PRECONDITION",
                                 "ABORTED",
                                 "OUT_OF_RANGE",
                                 "UNIMPLEMENTED",
                                 "INTERNAL",
                                 "UNAVAILABLE",
                                 "DATA_LOSS",
                                 "UNAUTHENTICATED"};
  const int i = static_cast<int>(code);
  return i >= 0 && i < 17 ? kNames[i] : "UNKNOWN";
}

// Prints a failed call as "cellctl: CODE: message (reason R, field F)" and returns the exit code.
int Fail(const grpc::Status& status) {
  std::string extra;
  google::rpc::Status rich;
  if (!status.error_details().empty() && rich.ParseFromString(status.error_details())) {
    for (const auto& any : rich.details()) {
      google::rpc::ErrorInfo info;
      if (any.UnpackTo(&info)) {
        extra = " (reason " + info.reason();
        if (info.metadata().count("field")) extra += ", field " + info.metadata().at("field");
        extra += ")";
      }
    }
  }
  std::cerr << "cellctl: " << CodeName(status.error_code()) << ": " << status.error_message()
            << extra << "\n";
  return status.error_code() == grpc::StatusCode::UNAVAILABLE ? 3 : 1;
}

void PrintJson(const google::protobuf::Message& message) {
  std::string out;
  google::protobuf::util::JsonPrintOptions options;
  options.add_whitespace = true;
  options.always_print_primitive_fields = true;
  (void)google::protobuf::util::MessageToJsonString(message, &out, options);
  std::cout << out;
}

std::string Time(const google::protobuf::Timestamp& t) {
  return t.seconds() == 0 && t.nanos() == 0 ? "-" : TimeUtil::ToString(t);
}

void PrintOperation(const cell::v1::Operation& op) {
  const auto& m = op.metadata();
  std::cout << op.name() << "  " << m.kind() << "  "
            << (op.done() ? (op.has_error() ? "FAILED" : "DONE") : "RUNNING") << "  " << m.stage()
            << "  " << m.progress_percent() << "%\n";
  if (op.has_error()) {
    std::cout << "  error: " << CodeName(static_cast<grpc::StatusCode>(op.error().code())) << ": "
              << op.error().message() << "\n";
  }
  if (!m.target().empty()) std::cout << "  target: " << m.target() << "\n";
  std::cout << "  created " << Time(m.create_time()) << ", ended " << Time(m.end_time()) << "\n";
}

// Parses "a,b,c" into exactly `n` numbers; false if malformed.
bool ParseNumbers(const std::string& text, std::size_t n, std::vector<double>& out) {
  out.clear();
  std::stringstream stream(text);
  std::string item;
  while (std::getline(stream, item, ',')) {
    try {
      std::size_t used = 0;
      out.push_back(std::stod(item, &used));
      if (used != item.size()) return false;
    } catch (const std::exception&) {
      return false;
    }
  }
  return out.size() == n;
}

void SetPose(const std::vector<double>& v, cell::v1::Pose* pose) {
  pose->mutable_position()->set_x_mm(v[0]);
  pose->mutable_position()->set_y_mm(v[1]);
  pose->mutable_position()->set_z_mm(v[2]);
  pose->mutable_orientation()->set_w(v[3]);
  pose->mutable_orientation()->set_x(v[4]);
  pose->mutable_orientation()->set_y(v[5]);
  pose->mutable_orientation()->set_z(v[6]);
}

std::string PoseText(const cell::v1::Pose& p) {
  std::ostringstream out;
  out << std::fixed << std::setprecision(3) << "[" << p.position().x_mm() << ", "
      << p.position().y_mm() << ", " << p.position().z_mm() << "] mm  q=(" << std::setprecision(6)
      << p.orientation().w() << ", " << p.orientation().x() << ", " << p.orientation().y() << ", "
      << p.orientation().z() << ")";
  return out.str();
}

void PrintRobotState(const cell::v1::RobotState& s) {
  std::cout << "sequence   " << s.sequence()
            << "  (t = " << TimeUtil::DurationToMilliseconds(s.cell_time()) / 1000.0 << " s)\n"
            << "mode       " << cell::v1::RobotMode_Name(s.mode()) << "  motion " << s.motion_id()
            << " " << cell::v1::MotionStatus_Name(s.motion_status()) << "\n"
            << "joints     ";
  for (double q : s.joint_positions_deg())
    std::cout << std::fixed << std::setprecision(3) << q << " ";
  std::cout << "deg\n"
            << "flange     " << PoseText(s.base_wrist_pose()) << "\n"
            << "tool       " << PoseText(s.base_tool_pose()) << "\n"
            << "tcp speed  " << s.tcp_speed_mm_per_s() << " mm/s\n"
            << "faults     protective_stop=" << s.faults().protective_stop()
            << " emergency_stop=" << s.faults().emergency_stop()
            << " link_lost=" << s.faults().link_lost() << "\n";
  std::cout.unsetf(std::ios::floatfield);
}

class Client {
 public:
  explicit Client(const Options& options)
      : options_(options),
        channel_(grpc::CreateChannel(options.address, grpc::InsecureChannelCredentials())),
        cell_(cell::v1::CellService::NewStub(channel_)),
        ops_(cell::v1::OperationsService::NewStub(channel_)),
        health_(grpc::health::v1::Health::NewStub(channel_)),
        sim_(cell::v1::SimService::NewStub(channel_)) {}

  void Deadline(grpc::ClientContext& context, double extra_s = 0.0) const {
    context.set_deadline(
        std::chrono::system_clock::now() +
        std::chrono::milliseconds(static_cast<long>((options_.timeout_s + extra_s) * 1000.0)));
  }

  int Info() {
    grpc::ClientContext context;
    Deadline(context);
    cell::v1::GetCellInfoResponse response;
    auto status = cell_->GetCellInfo(&context, {}, &response);
    if (!status.ok()) return Fail(status);
    if (options_.json) {
      PrintJson(response);
      return 0;
    }
    const auto& info = response.info();
    std::cout << "server version  " << info.server_version() << "\n"
              << "cell kind       " << cell::v1::CellKind_Name(info.cell_kind()) << "\n"
              << "database        " << info.database_path() << " (schema v"
              << info.database_schema_version() << ")\n"
              << "started         " << Time(info.start_time()) << "\n"
              << "drivers         " << (info.drivers().empty() ? "(none)" : "") << "\n";
    for (const auto& d : info.drivers()) {
      std::cout << "  " << d.id() << "  " << d.type() << "  " << d.model() << "  "
                << cell::v1::LifecycleState_Name(d.state()) << " " << d.fault_reason() << "\n";
    }
    return 0;
  }

  int State() {
    grpc::ClientContext context;
    Deadline(context);
    cell::v1::GetCellStateResponse response;
    auto status = cell_->GetCellState(&context, {}, &response);
    if (!status.ok()) return Fail(status);
    if (options_.json) {
      PrintJson(response);
      return 0;
    }
    const auto& s = response.state();
    std::cout << "mode              " << cell::v1::CellMode_Name(s.mode()) << "\n"
              << "motion operation  "
              << (s.motion_operation().empty() ? "(none)" : s.motion_operation()) << "\n"
              << "running           " << s.running_operations_size() << "\n";
    for (const auto& name : s.running_operations()) std::cout << "  " << name << "\n";
    return 0;
  }

  int Health() {
    grpc::ClientContext context;
    Deadline(context);
    grpc::health::v1::HealthCheckResponse response;
    auto status = health_->Check(&context, {}, &response);
    if (!status.ok()) return Fail(status);
    if (options_.json) {
      PrintJson(response);
    } else {
      std::cout << grpc::health::v1::HealthCheckResponse_ServingStatus_Name(response.status())
                << "\n";
    }
    return response.status() == grpc::health::v1::HealthCheckResponse::SERVING ? 0 : 1;
  }

  int Backup(const std::string& id) {
    grpc::ClientContext context;
    Deadline(context);
    cell::v1::BackupDatabaseRequest request;
    request.set_backup_id(id);
    cell::v1::BackupDatabaseResponse response;
    auto status = cell_->BackupDatabase(&context, request, &response);
    if (!status.ok()) return Fail(status);
    return Show(response.operation());
  }

  int List(const std::string& filter, int page_size) {
    cell::v1::ListOperationsRequest request;
    request.set_filter(filter);
    request.set_page_size(page_size);
    cell::v1::ListOperationsResponse all;
    do {
      grpc::ClientContext context;
      Deadline(context);
      cell::v1::ListOperationsResponse page;
      auto status = ops_->ListOperations(&context, request, &page);
      if (!status.ok()) return Fail(status);
      for (auto& op : *page.mutable_operations()) *all.add_operations() = std::move(op);
      request.set_page_token(page.next_page_token());
    } while (!request.page_token().empty());
    if (options_.json) {
      PrintJson(all);
      return 0;
    }
    if (all.operations().empty()) std::cout << "(no operations)\n";
    for (const auto& op : all.operations()) PrintOperation(op);
    return 0;
  }

  int Get(const std::string& name) {
    grpc::ClientContext context;
    Deadline(context);
    cell::v1::GetOperationRequest request;
    request.set_name(name);
    cell::v1::GetOperationResponse response;
    auto status = ops_->GetOperation(&context, request, &response);
    if (!status.ok()) return Fail(status);
    return Show(response.operation());
  }

  int Wait(const std::string& name, double for_s) {
    grpc::ClientContext context;
    Deadline(context, for_s);
    cell::v1::WaitOperationRequest request;
    request.set_name(name);
    *request.mutable_timeout() =
        TimeUtil::MillisecondsToDuration(static_cast<int64_t>(for_s * 1000.0));
    cell::v1::WaitOperationResponse response;
    auto status = ops_->WaitOperation(&context, request, &response);
    if (!status.ok()) return Fail(status);
    return Show(response.operation());
  }

  int Watch(const std::string& name) {
    grpc::ClientContext context;
    cell::v1::WatchOperationRequest request;
    request.set_name(name);
    auto reader = ops_->WatchOperation(&context, request);
    cell::v1::WatchOperationResponse message;
    cell::v1::Operation last;
    while (reader->Read(&message)) {
      last = message.operation();
      if (options_.json) {
        std::string line;
        (void)google::protobuf::util::MessageToJsonString(message, &line);
        std::cout << line << "\n" << std::flush;
      } else {
        std::cout << last.metadata().stage() << " " << last.metadata().progress_percent() << "%\n"
                  << std::flush;
      }
    }
    auto status = reader->Finish();
    if (!status.ok()) return Fail(status);
    if (!options_.json) PrintOperation(last);
    return last.has_error() ? 1 : 0;
  }

  int Cancel(const std::string& name) {
    grpc::ClientContext context;
    Deadline(context);
    cell::v1::CancelOperationRequest request;
    request.set_name(name);
    cell::v1::CancelOperationResponse response;
    auto status = ops_->CancelOperation(&context, request, &response);
    if (!status.ok()) return Fail(status);
    return Show(response.operation());
  }

  // Unary call with the deadline, printing the response as JSON or via `print`.
  template <typename Stub, typename Request, typename Response, typename Print>
  int Call(Stub& stub,
           grpc::Status (Stub::*method)(grpc::ClientContext*, const Request&, Response*),
           const Request& request, Print print) {
    grpc::ClientContext context;
    Deadline(context);
    Response response;
    const auto status = (stub.*method)(&context, request, &response);
    if (!status.ok()) return Fail(status);
    if (options_.json) {
      PrintJson(response);
    } else {
      print(response);
    }
    return 0;
  }

  int RobotState() {
    return Call(*cell_, &cell::v1::CellService::Stub::GetRobotState,
                cell::v1::GetRobotStateRequest(),
                [](const cell::v1::GetRobotStateResponse& r) { PrintRobotState(r.state()); });
  }

  int RobotStream(std::int64_t count, int decimation) {
    grpc::ClientContext context;
    cell::v1::StreamRobotStateRequest request;
    request.set_max_messages(count);
    request.set_decimation(decimation);
    auto reader = cell_->StreamRobotState(&context, request);
    cell::v1::StreamRobotStateResponse message;
    while (reader->Read(&message)) {
      std::string line;
      (void)google::protobuf::util::MessageToJsonString(message, &line);
      std::cout << line << "\n" << std::flush;
    }
    const auto status = reader->Finish();
    return status.ok() ? 0 : Fail(status);
  }

  int RobotMove(const cell::v1::MoveToRequest& request, bool wait) {
    grpc::ClientContext context;
    Deadline(context);
    cell::v1::MoveToResponse response;
    const auto status = cell_->MoveTo(&context, request, &response);
    if (!status.ok()) return Fail(status);
    if (!wait) return Show(response.operation());
    return Wait(response.operation().name(), 600.0);
  }

  int RobotJog(const cell::v1::JogRequest& request) {
    return Call(*cell_, &cell::v1::CellService::Stub::Jog, request,
                [](const cell::v1::JogResponse& r) { PrintRobotState(r.state()); });
  }

  int RobotStop() {
    return Call(*cell_, &cell::v1::CellService::Stub::Stop, cell::v1::StopRequest(),
                [](const cell::v1::StopResponse& r) {
                  if (!r.cancelled_operation().empty()) {
                    std::cout << "cancelled " << r.cancelled_operation() << "\n";
                  }
                  PrintRobotState(r.state());
                });
  }

  int RobotReset() {
    return Call(*cell_, &cell::v1::CellService::Stub::ResetProtectiveStop,
                cell::v1::ResetProtectiveStopRequest(),
                [](const cell::v1::ResetProtectiveStopResponse& r) { PrintRobotState(r.state()); });
  }

  int RobotTool(const cell::v1::SetToolRequest& request) {
    return Call(*cell_, &cell::v1::CellService::Stub::SetTool, request,
                [](const cell::v1::SetToolResponse& r) { PrintRobotState(r.state()); });
  }

  int SimTruth() {
    return Call(*sim_, &cell::v1::SimService::Stub::GetRobotTruth, cell::v1::GetRobotTruthRequest(),
                [](const cell::v1::GetRobotTruthResponse& r) {
                  std::cout << "true flange      " << PoseText(r.true_base_wrist_pose()) << "\n"
                            << "reported flange  " << PoseText(r.reported_state().base_wrist_pose())
                            << "\n"
                            << "true tool tip    " << PoseText(r.true_base_tool_pose()) << "\n"
                            << "flange error     " << r.flange_position_error_mm() << " mm\n";
                });
  }

  int SimFault(const cell::v1::InjectRobotFaultRequest& request) {
    return Call(*sim_, &cell::v1::SimService::Stub::InjectRobotFault, request,
                [](const cell::v1::InjectRobotFaultResponse& r) { PrintRobotState(r.state()); });
  }

  static void PrintClock(const cell::v1::SimClock& c) {
    std::cout << "time " << TimeUtil::DurationToMilliseconds(c.cell_time()) / 1000.0 << " s, "
              << c.cycles() << " cycles, "
              << (c.free_running() ? std::string("free-running")
                  : c.real_time_factor() == 0.0
                      ? std::string("paused")
                      : std::to_string(c.real_time_factor()) + " x real time")
              << "\n";
  }

  int SimClock(bool set, const cell::v1::SetSimClockRequest& request) {
    if (!set) {
      return Call(*sim_, &cell::v1::SimService::Stub::GetSimClock, cell::v1::GetSimClockRequest(),
                  [](const cell::v1::GetSimClockResponse& r) { PrintClock(r.clock()); });
    }
    return Call(*sim_, &cell::v1::SimService::Stub::SetSimClock, request,
                [](const cell::v1::SetSimClockResponse& r) { PrintClock(r.clock()); });
  }

  int SimStep(std::int64_t cycles) {
    cell::v1::StepSimClockRequest request;
    request.set_cycles(cycles);
    return Call(*sim_, &cell::v1::SimService::Stub::StepSimClock, request,
                [](const cell::v1::StepSimClockResponse& r) { PrintClock(r.clock()); });
  }

  static void PrintProfile(const cell::v1::Profile& p) {
    double y_min = INFINITY, y_max = -INFINITY, z_min = INFINITY, z_max = -INFINITY;
    for (int i = 0; i < p.y_mm_size(); ++i) {
      if (i >= p.valid_size() || !p.valid(i)) continue;
      y_min = std::min(y_min, p.y_mm(i));
      y_max = std::max(y_max, p.y_mm(i));
      z_min = std::min(z_min, p.z_mm(i));
      z_max = std::max(z_max, p.z_mm(i));
    }
    std::cout << "sequence   " << p.sequence() << "\n"
              << "exposure   "
              << TimeUtil::DurationToMicroseconds(p.exposure_start_cell_time()) / 1e6 << " .. "
              << TimeUtil::DurationToMicroseconds(p.exposure_end_cell_time()) / 1e6 << " s\n"
              << "valid      " << p.valid_count() << " of " << p.y_mm_size() << " points\n";
    if (p.valid_count() > 0) {
      std::cout << std::fixed << std::setprecision(3) << "y          " << y_min << " .. " << y_max
                << " mm\n"
                << "z          " << z_min << " .. " << z_max << " mm\n";
      std::cout.unsetf(std::ios::floatfield);
    }
  }

  int ScannerProfile() {
    return Call(*cell_, &cell::v1::CellService::Stub::GetLatestProfile,
                cell::v1::GetLatestProfileRequest(),
                [](const cell::v1::GetLatestProfileResponse& r) {
                  PrintProfile(r.profile());
                  std::cout << "mode       " << cell::v1::ScannerMode_Name(r.mode()) << "\n";
                });
  }

  int ScannerStart(double rate_hz) {
    cell::v1::StartProfileScannerRequest request;
    request.set_rate_hz(rate_hz);
    return Call(*cell_, &cell::v1::CellService::Stub::StartProfileScanner, request,
                [](const cell::v1::StartProfileScannerResponse& r) {
                  std::cout << cell::v1::ScannerMode_Name(r.mode()) << "\n";
                });
  }

  int ScannerStop() {
    return Call(*cell_, &cell::v1::CellService::Stub::StopProfileScanner,
                cell::v1::StopProfileScannerRequest(),
                [](const cell::v1::StopProfileScannerResponse& r) {
                  std::cout << cell::v1::ScannerMode_Name(r.mode()) << "\n";
                });
  }

  int ScannerTrigger() {
    return Call(*cell_, &cell::v1::CellService::Stub::TriggerProfile,
                cell::v1::TriggerProfileRequest(),
                [](const cell::v1::TriggerProfileResponse& r) { PrintProfile(r.profile()); });
  }

  int CameraSnapshot(const std::string& id, const std::string& out) {
    cell::v1::GetCameraImageRequest request;
    request.set_camera_id(id);
    grpc::ClientContext context;
    Deadline(context, 30.0);
    cell::v1::GetCameraImageResponse response;
    const auto status = cell_->GetCameraImage(&context, request, &response);
    if (!status.ok()) return Fail(status);
    std::ofstream file(out, std::ios::binary | std::ios::trunc);
    file.write(response.png_data().data(),
               static_cast<std::streamsize>(response.png_data().size()));
    file.close();
    if (!file) {
      std::cerr << "cellctl: cannot write " << out << "\n";
      return 1;
    }
    std::cout << "wrote " << out << "  (camera " << response.camera_id() << ", "
              << response.width_px() << "x" << response.height_px() << " px, frame "
              << response.sequence()
              << ", t = " << TimeUtil::DurationToMilliseconds(response.cell_time()) / 1000.0
              << " s)\n";
    return 0;
  }

  int SimSensors() {
    return Call(*sim_, &cell::v1::SimService::Stub::GetSensorTruth,
                cell::v1::GetSensorTruthRequest(), [](const cell::v1::GetSensorTruthResponse& r) {
                  std::cout << "T_wrist_laser    " << PoseText(r.true_wrist_laser_pose()) << "\n"
                            << "T_wrist_tool     " << PoseText(r.true_wrist_tool_pose()) << "\n"
                            << "T_world_laser    " << PoseText(r.true_world_laser_pose()) << "\n"
                            << "T_world_tool     " << PoseText(r.true_world_tool_pose()) << "\n"
                            << "T_world_part     " << PoseText(r.world_part_pose()) << "\n"
                            << "ball centre      [" << r.ball_center().x_mm() << ", "
                            << r.ball_center().y_mm() << ", " << r.ball_center().z_mm()
                            << "] mm, diameter " << r.ball_diameter_mm() << " mm\n";
                  for (const auto& c : r.cameras()) {
                    const auto& k = c.intrinsics();
                    std::cout << "camera " << c.camera_id() << "  "
                              << PoseText(c.world_camera_pose()) << "\n  " << k.width_px() << "x"
                              << k.height_px() << " px, f " << k.fx_px() << " px, c (" << k.cx_px()
                              << ", " << k.cy_px() << "), k1 " << k.k1() << " k2 " << k.k2()
                              << " k3 " << k.k3() << "\n";
                  }
                });
  }

  int SimPlacePart(const cell::v1::PlacePartRequest& request) {
    return Call(*sim_, &cell::v1::SimService::Stub::PlacePart, request,
                [&](const cell::v1::PlacePartResponse& r) {
                  if (request.has_random_seed()) {
                    std::cout << "seed             " << request.random_seed() << "\n";
                  }
                  std::cout << "T_world_part     " << PoseText(r.world_part_pose()) << "\n";
                });
  }

  int SimScannerFault(const cell::v1::InjectScannerFaultRequest& request) {
    return Call(*sim_, &cell::v1::SimService::Stub::InjectScannerFault, request,
                [](const cell::v1::InjectScannerFaultResponse&) { std::cout << "injected\n"; });
  }

 private:
  int Show(const cell::v1::Operation& op) {
    if (options_.json) {
      PrintJson(op);
    } else {
      PrintOperation(op);
    }
    return op.has_error() ? 1 : 0;
  }

  Options options_;
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<cell::v1::CellService::Stub> cell_;
  std::unique_ptr<cell::v1::OperationsService::Stub> ops_;
  std::unique_ptr<grpc::health::v1::Health::Stub> health_;
  std::unique_ptr<cell::v1::SimService::Stub> sim_;
};

}  // namespace

int main(int argc, char** argv) {
  Options options;
  CLI::App cli{"cellctl: command-line client of the robot cell server"};
  cli.require_subcommand(1);
  cli.add_option("-a,--address", options.address, "server address host:port")
      ->envname("CELLCTL_ADDRESS")
      ->capture_default_str();
  cli.add_flag("--json", options.json, "machine-readable JSON output");
  cli.add_option("--timeout-s", options.timeout_s, "deadline of each call in seconds")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();

  auto* info = cli.add_subcommand("info", "server version, cell kind, drivers");
  auto* state = cli.add_subcommand("state", "cell mode and running operations");
  auto* health = cli.add_subcommand("health", "grpc.health.v1 status (exit 0 when SERVING)");
  auto* backup = cli.add_subcommand("backup", "start an online backup of the cell database");
  std::string backup_id;
  backup->add_option("--id", backup_id, "backup id ([a-z][a-z0-9-]*); default from the time");

  auto* ops = cli.add_subcommand("ops", "long-running operations");
  ops->require_subcommand(1);
  std::string name, filter;
  int page_size = 0;
  double for_s = 60.0;
  auto* list = ops->add_subcommand("list", "list operations, newest first");
  list->add_option("--filter", filter, "e.g. 'done = false' or 'kind = \"backup_database\"'");
  list->add_option("--page-size", page_size, "operations per request")->check(CLI::Range(0, 1000));
  auto* get = ops->add_subcommand("get", "show one operation");
  auto* wait = ops->add_subcommand("wait", "wait until an operation is done");
  wait->add_option("--for-s", for_s, "wait at most this long")->check(CLI::Range(0.0, 600.0));
  auto* watch = ops->add_subcommand("watch", "stream an operation's progress until done");
  auto* cancel = ops->add_subcommand("cancel", "ask an operation to stop");
  for (auto* sub : {get, wait, watch, cancel}) {
    sub->add_option("name", name, "operations/{operation}")->required();
  }

  auto* robot = cli.add_subcommand("robot", "the robot: state, motion, jog, stop, tool");
  robot->require_subcommand(1);
  auto* robot_state = robot->add_subcommand("state", "the latest controller cycle");
  auto* robot_stream = robot->add_subcommand("stream", "stream states as JSON lines");
  std::int64_t count = 0;
  int decimation = 1;
  robot_stream->add_option("--count", count, "stop after N messages (0: until interrupted)");
  robot_stream->add_option("--decimation", decimation, "every n-th cycle")
      ->check(CLI::Range(1, 250));
  auto* robot_move = robot->add_subcommand("move", "move to joints or a tool pose (waits)");
  std::string joints_deg, pose_text;
  bool linear = false, no_wait = false;
  double speed_mm_per_s = 0.0, speed_fraction = 0.0;
  auto* joints_opt = robot_move->add_option("--joints-deg", joints_deg, "J1,..,J6 in degrees");
  auto* pose_opt =
      robot_move->add_option("--pose", pose_text, "X,Y,Z (mm),QW,QX,QY,QZ: T_base_tool");
  joints_opt->excludes(pose_opt);
  robot_move->add_flag("--linear", linear, "straight line of the tool (needs --pose)");
  robot_move->add_option("--speed-mm-per-s", speed_mm_per_s, "linear speed (default 50)");
  robot_move->add_option("--speed-fraction", speed_fraction, "joint speed fraction (default 0.25)");
  robot_move->add_flag("--no-wait", no_wait, "return the operation at once");
  auto* robot_jog = robot->add_subcommand("jog", "hold-to-run jog along one axis");
  std::string frame = "base", axis;
  double speed = 0.0;
  int hold_ms = 0;
  robot_jog->add_option("--frame", frame, "base, tool or joint")
      ->check(CLI::IsMember({"base", "tool", "joint"}));
  robot_jog->add_option("--axis", axis, "x, y, z (mm/s), rx, ry, rz (deg/s) or j1..j6 (deg/s)")
      ->required()
      ->check(CLI::IsMember({"x", "y", "z", "rx", "ry", "rz", "j1", "j2", "j3", "j4", "j5", "j6"}));
  robot_jog->add_option("--speed", speed, "signed speed along the axis")->required();
  robot_jog->add_option("--hold-ms", hold_ms, "how long the jog holds (default 200)")
      ->check(CLI::Range(1, 1000));
  auto* robot_stop = robot->add_subcommand("stop", "controlled stop; cancels the motion");
  auto* robot_reset = robot->add_subcommand("reset", "reset a protective stop");
  auto* robot_tool = robot->add_subcommand("tool", "select the tool transform T_wrist_tool");
  std::string tool_text;
  robot_tool->add_option("--pose", tool_text, "X,Y,Z (mm),QW,QX,QY,QZ")->required();

  auto* simc = cli.add_subcommand("sim", "the mock cell's simulation API");
  simc->require_subcommand(1);
  auto* sim_truth = simc->add_subcommand("truth", "true flange and tool pose vs the report");
  auto* sim_fault = simc->add_subcommand("fault", "inject a fault");
  std::string fault;
  int latency_ms = 0, window_ms = 0;
  sim_fault
      ->add_option("kind", fault,
                   "protective-stop, estop-press, estop-release, link-loss, link-restore, "
                   "latency-spike")
      ->required()
      ->check(CLI::IsMember({"protective-stop", "estop-press", "estop-release", "link-loss",
                             "link-restore", "latency-spike"}));
  sim_fault->add_option("--latency-ms", latency_ms, "latency-spike: latency");
  sim_fault->add_option("--window-ms", window_ms, "latency-spike: how long");
  auto* sim_clock = simc->add_subcommand("clock", "show or set the simulated clock");
  double factor = -1.0;
  bool pause = false, free_running = false;
  auto* factor_opt = sim_clock->add_option("--factor", factor, "simulated s per wall s");
  auto* pause_opt = sim_clock->add_flag("--pause", pause, "pause (then use sim step)");
  auto* free_opt = sim_clock->add_flag("--free-running", free_running, "as fast as possible");
  factor_opt->excludes(pause_opt)->excludes(free_opt);
  pause_opt->excludes(free_opt);
  auto* sim_step = simc->add_subcommand("step", "advance a paused clock");
  std::int64_t cycles = 0;
  sim_step->add_option("--cycles", cycles, "4 ms controller cycles")->required();
  auto* sim_sensors =
      simc->add_subcommand("sensors", "true laser and tool mountings, cameras, part, ball");
  auto* sim_place = simc->add_subcommand("place-part", "put the part at a seeded random pose");
  std::uint64_t place_seed = 0;
  std::string place_pose;
  auto* seed_opt = sim_place->add_option("--seed", place_seed, "seed of the random pose");
  auto* place_pose_opt =
      sim_place->add_option("--pose", place_pose, "X,Y,Z (mm),QW,QX,QY,QZ: T_world_part");
  seed_opt->excludes(place_pose_opt);
  auto* sim_scanner_fault = simc->add_subcommand("scanner-fault", "inject a scanner fault");
  std::string scanner_fault;
  int fault_duration_ms = 0;
  double fault_sigma_mm = 0.0;
  sim_scanner_fault->add_option("kind", scanner_fault, "disconnect, reconnect, dropout, noise")
      ->required()
      ->check(CLI::IsMember({"disconnect", "reconnect", "dropout", "noise"}));
  sim_scanner_fault->add_option("--duration-ms", fault_duration_ms, "dropout: how long");
  sim_scanner_fault->add_option("--sigma-mm", fault_sigma_mm,
                                "noise: range noise (1 sigma); negative restores");

  auto* scanner = cli.add_subcommand("scanner", "the laser profile scanner");
  scanner->require_subcommand(1);
  auto* scanner_profile = scanner->add_subcommand("profile", "the latest profile");
  bool profile_json = false;
  scanner_profile->add_flag("--json", profile_json, "the whole profile as JSON");
  auto* scanner_start = scanner->add_subcommand("start", "free-running at a rate");
  double rate_hz = 0.0;
  scanner_start->add_option("--rate-hz", rate_hz, "profiles per second")->required();
  auto* scanner_stop = scanner->add_subcommand("stop", "stop free-running");
  auto* scanner_trigger = scanner->add_subcommand("trigger", "one stop-and-look profile");

  auto* camera = cli.add_subcommand("camera", "the cameras");
  camera->require_subcommand(1);
  auto* camera_snapshot = camera->add_subcommand("snapshot", "grab one frame as PNG");
  std::string camera_id, camera_out;
  camera_snapshot->add_option("--id", camera_id, "camera id (see info)")->required();
  camera_snapshot->add_option("--out", camera_out, "PNG file to write")->required();

  try {
    cli.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return cli.exit(e) == 0 ? 0 : 2;
  }
  auto usage = [](const std::string& message) {
    std::cerr << "cellctl: " << message << "\n";
    return 2;
  };

  Client client(options);
  if (*info) return client.Info();
  if (*state) return client.State();
  if (*health) return client.Health();
  if (*backup) return client.Backup(backup_id);
  if (*list) return client.List(filter, page_size);
  if (*get) return client.Get(name);
  if (*wait) return client.Wait(name, for_s);
  if (*watch) return client.Watch(name);
  if (*cancel) return client.Cancel(name);
  if (*robot_state) return client.RobotState();
  if (*robot_stream) return client.RobotStream(count, decimation);
  if (*robot_move) {
    cell::v1::MoveToRequest request;
    std::vector<double> v;
    if (*joints_opt) {
      if (!ParseNumbers(joints_deg, 6, v)) return usage("--joints-deg needs 6 numbers: J1,..,J6");
      for (double q : v) request.mutable_joints()->add_positions_deg(q);
    } else if (*pose_opt) {
      if (!ParseNumbers(pose_text, 7, v)) return usage("--pose needs 7 numbers: X,Y,Z,QW,QX,QY,QZ");
      SetPose(v, request.mutable_base_tool_pose());
    } else {
      return usage("robot move needs --joints-deg or --pose");
    }
    request.set_kind(linear ? cell::v1::MOTION_KIND_LINEAR : cell::v1::MOTION_KIND_JOINT);
    request.set_speed_mm_per_s(speed_mm_per_s);
    request.set_speed_fraction(speed_fraction);
    return client.RobotMove(request, !no_wait);
  }
  if (*robot_jog) {
    cell::v1::JogRequest request;
    request.set_hold_ms(hold_ms);
    const bool joint_axis = axis[0] == 'j';
    if ((frame == "joint") != joint_axis) {
      return usage("--frame joint goes with --axis j1..j6, base and tool with x..rz");
    }
    if (joint_axis) {
      request.set_frame(cell::v1::JOG_FRAME_JOINT);
      for (int i = 1; i <= 6; ++i) {
        request.add_joint_speeds_deg_per_s(axis == "j" + std::to_string(i) ? speed : 0.0);
      }
    } else {
      request.set_frame(frame == "base" ? cell::v1::JOG_FRAME_BASE : cell::v1::JOG_FRAME_TOOL);
      auto* lin = request.mutable_linear_velocity();
      auto* ang = request.mutable_angular_velocity();
      if (axis == "x") lin->set_x_mm_per_s(speed);
      if (axis == "y") lin->set_y_mm_per_s(speed);
      if (axis == "z") lin->set_z_mm_per_s(speed);
      if (axis == "rx") ang->set_x_deg_per_s(speed);
      if (axis == "ry") ang->set_y_deg_per_s(speed);
      if (axis == "rz") ang->set_z_deg_per_s(speed);
    }
    return client.RobotJog(request);
  }
  if (*robot_stop) return client.RobotStop();
  if (*robot_reset) return client.RobotReset();
  if (*robot_tool) {
    std::vector<double> v;
    if (!ParseNumbers(tool_text, 7, v)) return usage("--pose needs 7 numbers: X,Y,Z,QW,QX,QY,QZ");
    cell::v1::SetToolRequest request;
    SetPose(v, request.mutable_wrist_tool_pose());
    return client.RobotTool(request);
  }
  if (*sim_truth) return client.SimTruth();
  if (*sim_fault) {
    static const std::map<std::string, cell::v1::RobotFault> kFaults = {
        {"protective-stop", cell::v1::ROBOT_FAULT_PROTECTIVE_STOP},
        {"estop-press", cell::v1::ROBOT_FAULT_EMERGENCY_STOP_PRESS},
        {"estop-release", cell::v1::ROBOT_FAULT_EMERGENCY_STOP_RELEASE},
        {"link-loss", cell::v1::ROBOT_FAULT_LINK_LOSS},
        {"link-restore", cell::v1::ROBOT_FAULT_LINK_RESTORE},
        {"latency-spike", cell::v1::ROBOT_FAULT_LATENCY_SPIKE}};
    cell::v1::InjectRobotFaultRequest request;
    request.set_fault(kFaults.at(fault));
    request.set_latency_ms(latency_ms);
    request.set_window_ms(window_ms);
    return client.SimFault(request);
  }
  if (*sim_clock) {
    cell::v1::SetSimClockRequest request;
    const bool set = *factor_opt || pause || free_running;
    request.set_free_running(free_running);
    request.set_real_time_factor(pause ? 0.0 : std::max(factor, 0.0));
    return client.SimClock(set, request);
  }
  if (*sim_step) return client.SimStep(cycles);
  if (*sim_sensors) return client.SimSensors();
  if (*sim_place) {
    cell::v1::PlacePartRequest request;
    if (*place_pose_opt) {
      std::vector<double> v;
      if (!ParseNumbers(place_pose, 7, v))
        return usage("--pose needs 7 numbers: X,Y,Z,QW,QX,QY,QZ");
      SetPose(v, request.mutable_world_part_pose());
    } else {
      request.set_random_seed(*seed_opt ? place_seed : std::random_device{}());
    }
    return client.SimPlacePart(request);
  }
  if (*sim_scanner_fault) {
    static const std::map<std::string, cell::v1::ScannerFault> kScannerFaults = {
        {"disconnect", cell::v1::SCANNER_FAULT_DISCONNECT},
        {"reconnect", cell::v1::SCANNER_FAULT_RECONNECT},
        {"dropout", cell::v1::SCANNER_FAULT_DROPOUT_BURST},
        {"noise", cell::v1::SCANNER_FAULT_NOISE_LEVEL}};
    cell::v1::InjectScannerFaultRequest request;
    request.set_fault(kScannerFaults.at(scanner_fault));
    request.set_duration_ms(fault_duration_ms);
    request.set_noise_sigma_mm(fault_sigma_mm);
    return client.SimScannerFault(request);
  }
  if (*scanner_profile) {
    if (profile_json) {
      options.json = true;
      return Client(options).ScannerProfile();
    }
    return client.ScannerProfile();
  }
  if (*scanner_start) return client.ScannerStart(rate_hz);
  if (*scanner_stop) return client.ScannerStop();
  if (*scanner_trigger) return client.ScannerTrigger();
  if (*camera_snapshot) return client.CameraSnapshot(camera_id, camera_out);
  return 2;
}
