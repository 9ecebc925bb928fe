#include "output.h"

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <iomanip>
#include <iostream>
#include <sstream>

#include <google/protobuf/util/json_util.h>
#include <google/protobuf/util/time_util.h>

#include "google/rpc/error_details.pb.h"

namespace cellctl {

using google::protobuf::util::TimeUtil;

const char* CodeName(int code) {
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
  return code >= 0 && code < 17 ? kNames[code] : "UNKNOWN";
}

std::string ErrorInfoSuffix(const google::rpc::Status& details) {
  for (const auto& any : details.details()) {
    google::rpc::ErrorInfo info;
    if (!any.UnpackTo(&info)) continue;
    std::string extra = " (reason " + info.reason();
    if (const auto field = info.metadata().find("field"); field != info.metadata().end()) {
      extra += ", field " + field->second;
    }
    return extra + ")";
  }
  return "";
}

int Fail(const grpc::Status& status) {
  google::rpc::Status rich;
  std::string extra;
  if (!status.error_details().empty() && rich.ParseFromString(status.error_details())) {
    extra = ErrorInfoSuffix(rich);
  }
  // gRPC's own answer for a method the server does not have carries no message.
  const std::string message =
      status.error_message().empty() && status.error_code() == grpc::StatusCode::UNIMPLEMENTED
          ? "the server does not implement this call"
          : status.error_message();
  std::cerr << "cellctl: " << CodeName(status.error_code()) << ": " << message << extra << "\n";
  return status.error_code() == grpc::StatusCode::UNAVAILABLE ? kExitUnreachable : kExitServerError;
}

int Fail(const google::rpc::Status& error) {
  std::cerr << "cellctl: " << CodeName(error.code()) << ": " << error.message()
            << ErrorInfoSuffix(error) << "\n";
  return kExitServerError;
}

int Complain(const std::string& message, int exit_code) {
  std::cerr << "cellctl: " << message << "\n";
  return exit_code;
}

void PrintJson(const google::protobuf::Message& message) {
  std::string out;
  google::protobuf::util::JsonPrintOptions options;
  options.add_whitespace = true;
  options.always_print_primitive_fields = true;
  (void)google::protobuf::util::MessageToJsonString(message, &out, options);
  std::cout << out;
}

std::string JsonLine(const google::protobuf::Message& message) {
  std::string line;
  (void)google::protobuf::util::MessageToJsonString(message, &line);
  return line;
}

std::string TimeText(const google::protobuf::Timestamp& t) {
  return t.seconds() == 0 && t.nanos() == 0 ? "-" : TimeUtil::ToString(t);
}

std::string SecondsText(const google::protobuf::Duration& d) {
  std::ostringstream out;
  out << std::fixed << std::setprecision(3)
      << static_cast<double>(TimeUtil::DurationToMicroseconds(d)) / 1e6 << " s";
  return out.str();
}

std::string PoseText(const cell::v1::Pose& p) {
  std::ostringstream out;
  out << std::fixed << std::setprecision(3) << "[" << p.position().x_mm() << ", "
      << p.position().y_mm() << ", " << p.position().z_mm() << "] mm  q=(" << std::setprecision(6)
      << p.orientation().w() << ", " << p.orientation().x() << ", " << p.orientation().y() << ", "
      << p.orientation().z() << ")";
  return out.str();
}

namespace {

std::string JointsText(const google::protobuf::RepeatedField<double>& joints) {
  std::ostringstream out;
  out << std::fixed << std::setprecision(3);
  for (double q : joints) out << q << " ";
  out << "deg";
  return out.str();
}

}  // namespace

void PrintOperation(const cell::v1::Operation& op) {
  const auto& m = op.metadata();
  std::cout << op.name() << "  " << m.kind() << "  "
            << (op.done() ? (op.has_error() ? "FAILED" : "DONE") : "RUNNING") << "  " << m.stage()
            << "  " << m.progress_percent() << "%" << (m.detached() ? "  (detached)" : "") << "\n";
  if (op.has_error()) {
    std::cout << "  error: " << CodeName(op.error().code()) << ": " << op.error().message()
              << ErrorInfoSuffix(op.error()) << "\n";
  }
  if (!m.target().empty()) std::cout << "  target: " << m.target() << "\n";
  if (!m.held_devices().empty()) {
    std::cout << "  holds:";
    for (const auto& device : m.held_devices()) std::cout << " " << device;
    std::cout << "\n";
  }
  std::cout << "  created " << TimeText(m.create_time()) << ", ended " << TimeText(m.end_time())
            << "\n";
}

ProgressPrinter::ProgressPrinter(std::ostream& out)
    : ProgressPrinter(out, &out == &std::cout && isatty(fileno(stdout)) != 0) {}

ProgressPrinter::ProgressPrinter(std::ostream& out, bool redraw) : out_(out), redraw_(redraw) {}

void ProgressPrinter::Update(const cell::v1::OperationMetadata& metadata) {
  const double percent = std::clamp(metadata.progress_percent(), 0.0, 100.0);
  if (!redraw_) {
    const int decile = static_cast<int>(std::floor(percent / 10.0));
    if (metadata.stage() == shown_ && decile == decile_) return;
    shown_ = metadata.stage();
    decile_ = decile;
    out_ << shown_ << " " << std::lround(percent) << "%\n" << std::flush;
    return;
  }
  constexpr int kBarWidth = 24;
  const auto filled = static_cast<std::size_t>(std::lround(percent / 100.0 * kBarWidth));
  std::ostringstream line;
  line << "[" << std::string(filled, '#') << std::string(kBarWidth - filled, '.') << "] "
       << std::setw(3) << std::lround(percent) << "%  " << metadata.stage();
  std::string text = line.str();
  if (text == shown_) return;
  // Blanks over the rest of a longer line drawn before.
  const std::size_t length = text.size();
  if (length < shown_.size()) text.append(shown_.size() - length, ' ');
  out_ << "\r" << text << std::flush;
  shown_ = text.substr(0, length);
  open_ = true;
}

void ProgressPrinter::Finish() {
  if (!open_) return;
  out_ << "\n" << std::flush;
  open_ = false;
}

void PrintRobotState(const cell::v1::RobotState& s) {
  std::cout << "sequence   " << s.sequence() << "  (t = " << SecondsText(s.cell_time()) << ")\n"
            << "mode       " << cell::v1::RobotMode_Name(s.mode()) << "  motion " << s.motion_id()
            << " " << cell::v1::MotionStatus_Name(s.motion_status()) << "\n"
            << "joints     " << JointsText(s.joint_positions_deg()) << "\n"
            << "flange     " << PoseText(s.base_wrist_pose()) << "\n"
            << "tool       " << PoseText(s.base_tool_pose()) << "\n"
            << "tcp speed  " << s.tcp_speed_mm_per_s() << " mm/s\n"
            << "faults     protective_stop=" << s.faults().protective_stop()
            << " emergency_stop=" << s.faults().emergency_stop()
            << " link_lost=" << s.faults().link_lost() << "\n";
}

void PrintProfile(const cell::v1::Profile& p) {
  double y_min = INFINITY, y_max = -INFINITY, z_min = INFINITY, z_max = -INFINITY;
  for (int i = 0; i < p.y_mm_size() && i < p.z_mm_size(); ++i) {
    if (i >= p.valid_size() || !p.valid(i)) continue;
    y_min = std::min(y_min, p.y_mm(i));
    y_max = std::max(y_max, p.y_mm(i));
    z_min = std::min(z_min, p.z_mm(i));
    z_max = std::max(z_max, p.z_mm(i));
  }
  std::cout << "sequence   " << p.sequence() << "\n"
            << "exposure   " << TimeUtil::DurationToMicroseconds(p.exposure_start_cell_time()) / 1e6
            << " .. " << TimeUtil::DurationToMicroseconds(p.exposure_end_cell_time()) / 1e6
            << " s\n"
            << "valid      " << p.valid_count() << " of " << p.y_mm_size() << " points\n";
  if (p.valid_count() > 0) {
    std::ostringstream range;
    range << std::fixed << std::setprecision(3) << "y          " << y_min << " .. " << y_max
          << " mm\n"
          << "z          " << z_min << " .. " << z_max << " mm\n";
    std::cout << range.str();
  }
}

void PrintLatchedPose(const cell::v1::LatchedPose& pose) {
  std::cout << "latched    sequence " << pose.sequence()
            << " at t = " << SecondsText(pose.cell_time()) << "\n"
            << "  joints   " << JointsText(pose.joint_positions_deg()) << "\n"
            << "  flange   " << PoseText(pose.base_wrist_pose()) << "\n"
            << "  tool     " << PoseText(pose.base_tool_pose()) << "\n";
}

void PrintLease(const cell::v1::CellState& state) {
  if (state.has_lease()) {
    const auto& lease = state.lease();
    std::cout << "lease             held by " << lease.client_name() << " (" << lease.peer()
              << ") since " << TimeText(lease.acquire_time())
              << ", last heartbeat at t = " << SecondsText(lease.last_heartbeat_cell_time())
              << ", timeout " << TimeUtil::DurationToMilliseconds(lease.lease_timeout()) << " ms\n";
  } else {
    std::cout << "lease             (free)\n";
  }
  if (state.has_last_lease_end()) {
    const auto& end = state.last_lease_end();
    std::cout << "last lease end    " << end.client_name() << ": "
              << cell::v1::LeaseEndReason_Name(end.reason())
              << " at t = " << SecondsText(end.end_cell_time())
              << " (last heartbeat at t = " << SecondsText(end.last_heartbeat_cell_time())
              << "), robot " << (end.robot_stopped() ? "stopped" : "not stopped") << ", "
              << end.cancelled_operations_size() << " operation(s) cancelled\n";
    for (const auto& name : end.cancelled_operations()) std::cout << "  " << name << "\n";
  } else {
    std::cout << "last lease end    (none yet)\n";
  }
}

bool ParseNumbers(const std::string& text, std::size_t n, std::vector<double>& out) {
  out.clear();
  std::stringstream stream(text);
  std::string item;
  while (std::getline(stream, item, ',')) {
    try {
      std::size_t used = 0;
      out.push_back(std::stod(item, &used));
      if (used != item.size() || !std::isfinite(out.back())) return false;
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

}  // namespace cellctl
