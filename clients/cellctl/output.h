#pragma once

// cellctl's printing and argument helpers: the one way it reports a failed call (the exit-code
// contract of the README), and the text forms of poses, states, profiles and operations.

#include <cstdint>
#include <iosfwd>
#include <string>
#include <vector>

#include <grpcpp/grpcpp.h>

#include "cell/v1/cell_service.pb.h"
#include "cell/v1/geometry.pb.h"
#include "cell/v1/operation.pb.h"
#include "cell/v1/robot_service.pb.h"
#include "cell/v1/sensor_service.pb.h"
#include "google/rpc/status.pb.h"

namespace cellctl {

/// Exit statuses (README "Calling the server").
inline constexpr int kExitOk = 0;
inline constexpr int kExitServerError = 1;
inline constexpr int kExitUsage = 2;
inline constexpr int kExitUnreachable = 3;

/// "INVALID_ARGUMENT" for a gRPC status code.
const char* CodeName(int code);

/// " (reason R, field F)" from the google.rpc.ErrorInfo in `details`; empty without one.
std::string ErrorInfoSuffix(const google::rpc::Status& details);

/// Prints a failed call as "cellctl: CODE: message (reason R, field F)" to stderr and returns
/// the exit status: 3 when the server cannot be reached (UNAVAILABLE), else 1.
int Fail(const grpc::Status& status);
/// The same for an operation's error (Operation.error); returns 1.
int Fail(const google::rpc::Status& error);
/// "cellctl: <message>" to stderr; returns `exit_code`.
int Complain(const std::string& message, int exit_code);

void PrintJson(const google::protobuf::Message& message);
/// The message as one line of proto3 JSON.
std::string JsonLine(const google::protobuf::Message& message);

std::string TimeText(const google::protobuf::Timestamp& t);
/// Seconds with millisecond resolution, e.g. "12.345 s".
std::string SecondsText(const google::protobuf::Duration& d);
std::string PoseText(const cell::v1::Pose& p);

void PrintOperation(const cell::v1::Operation& op);

/// Shows an operation's progress (its metadata's stage and percent) while it runs. On a
/// terminal: one line, a bar with the percent and the stage, redrawn in place ("\r") when what
/// it shows changes. Otherwise (a pipe, a file): a plain line "stage N%" per stage and per 10 %,
/// since a move reports progress every controller cycle. Finish() ends the redrawn line before
/// anything else is printed.
class ProgressPrinter {
 public:
  /// The terminal form when `out` is std::cout and stdout is a terminal.
  explicit ProgressPrinter(std::ostream& out);
  /// The terminal form when `redraw`.
  ProgressPrinter(std::ostream& out, bool redraw);
  ~ProgressPrinter() { Finish(); }
  ProgressPrinter(const ProgressPrinter&) = delete;
  ProgressPrinter& operator=(const ProgressPrinter&) = delete;

  void Update(const cell::v1::OperationMetadata& metadata);
  /// Ends the redrawn line (a newline); idempotent.
  void Finish();

 private:
  std::ostream& out_;
  bool redraw_;
  std::string shown_;  // the line as last drawn (terminal) or the last stage (plain)
  int decile_ = -1;
  bool open_ = false;  // a redrawn line waits for its newline
};

void PrintRobotState(const cell::v1::RobotState& s);
void PrintProfile(const cell::v1::Profile& p);
void PrintLatchedPose(const cell::v1::LatchedPose& pose);
void PrintLease(const cell::v1::CellState& state);

/// Parses "a,b,c" into exactly `n` finite numbers; false if malformed.
bool ParseNumbers(const std::string& text, std::size_t n, std::vector<double>& out);
/// X, Y, Z [mm], QW, QX, QY, QZ into `pose`.
void SetPose(const std::vector<double>& v, cell::v1::Pose* pose);

}  // namespace cellctl
