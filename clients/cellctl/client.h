#pragma once

// cellctl's commands: one method per command line, each returning the process exit status
// (output.h). Commands that move the robot or change a device run holding the control lease
// (WithLease) for their whole duration; reads never take it. Commands that wait for an
// operation show its progress and cancel it on Ctrl-C. The calibration commands are in
// calibrate.cpp, the teaching commands (edge models, locating, teaching, paths) in teach.cpp,
// the localisation commands (reference parts, localisations, path transfer) in part.cpp, the
// execution commands (executing a path, runs, the tracking error) in run.cpp.

#include <chrono>
#include <cstdint>
#include <functional>
#include <iostream>
#include <memory>
#include <optional>
#include <string>

#include <google/protobuf/util/time_util.h>
#include <grpcpp/grpcpp.h>

#include "cell/v1/calibration_service.grpc.pb.h"
#include "cell/v1/cell_service.grpc.pb.h"
#include "cell/v1/execution_service.grpc.pb.h"
#include "cell/v1/localisation_service.grpc.pb.h"
#include "cell/v1/operations_service.grpc.pb.h"
#include "cell/v1/robot_service.grpc.pb.h"
#include "cell/v1/sensor_service.grpc.pb.h"
#include "cell/v1/sim_service.grpc.pb.h"
#include "cell/v1/teaching_service.grpc.pb.h"
#include "grpc/health/v1/health.grpc.pb.h"
#include "lease_keeper.h"
#include "output.h"
#include "scan_writer.h"
#include "teach.h"

namespace cellctl {

/// The server waits up to this for a profile's latched pose (scan_pose_timeout_ms, default 5 s
/// of cell time) [s]; a client waiting for a profile with its pose (a trigger, a session's look,
/// the last profile of a scan) allows it on top of its deadline.
inline constexpr double kPoseWaitS = 5.0;

struct Options {
  std::string address = "127.0.0.1:50051";
  bool json = false;
  double timeout_s = 10.0;  ///< [s] deadline of each unary call; also the wait for a lease grant
  std::string client_name;  ///< the lease holder's name; default "cellctl@<hostname>"
  /// A lease held elsewhere (e.g. by `cellctl lease hold`) to send instead of taking one.
  std::string lease_id;
};

/// "cellctl@<hostname>".
std::string DefaultClientName();

/// The lease a command runs under: taken by this process (a LeaseKeeper) or given with
/// --lease-id.
class CommandLease {
 public:
  CommandLease(std::string id, const LeaseKeeper* keeper) : id_(std::move(id)), keeper_(keeper) {}
  void Attach(grpc::ClientContext& context, bool detach = false) const {
    AttachLease(context, id_, detach);
  }
  /// Why our own lease was lost while the command ran; nullopt while held (or not ours).
  std::optional<grpc::Status> Lost() const { return keeper_ ? keeper_->Lost() : std::nullopt; }

 private:
  std::string id_;
  const LeaseKeeper* keeper_;
};

class Client {
 public:
  explicit Client(const Options& options);

  // --- the cell
  int Info();
  int State();
  int Health();
  int Backup(const std::string& id);
  int LeaseHold(double seconds);
  int LeaseStatus();

  // --- operations
  int List(const std::string& filter, int page_size);
  int Get(const std::string& name);
  int Wait(const std::string& name, double for_s);
  int Watch(const std::string& name);
  int Cancel(const std::string& name);

  // --- the robot
  int RobotState();
  int RobotStream(std::int64_t count, int decimation);
  /// Holds the lease until the move_to operation is done (printing progress), unless
  /// `!wait`: then the operation must be `detach`ed and runs on after cellctl exits.
  int RobotMove(const cell::v1::MoveToRequest& request, bool wait, bool detach);
  /// One jog (held for its hold_ms), or refreshed every ~100 ms for `duration_s`; then Stop.
  int RobotJog(const cell::v1::JogRequest& request, double duration_s);
  int RobotStop();
  int RobotReset();
  int RobotTool(const cell::v1::SetToolRequest& request);

  // --- the sensors
  int ScannerProfile();
  int ScannerStart(double rate_hz);
  int ScannerStop();
  int ScannerTrigger(bool wait_for_pose);
  /// StreamScan into `path` until `count` profiles (0: until SIGINT or SIGTERM).
  int ScannerRecord(const std::string& path, std::int64_t count, ScanFormat format);
  /// A scan operation, waited for under the lease; with `path`, its profiles recorded there.
  int ScannerScan(const cell::v1::ScanRequest& request, const std::string& path, ScanFormat format,
                  bool detach);
  int CameraSnapshot(const std::string& id, const std::string& out);

  // --- calibration (calibrate.cpp)
  /// The procedure's operation, started and followed under the lease (`detach`ed if asked),
  /// then its quality report (or, with --json, its result message).
  int CalibrateLaser(const cell::v1::CalibrateLaserRequest& request, bool detach);
  int CalibrateTool(const cell::v1::CalibrateToolRequest& request, bool detach);
  int CalibrateOverhead(const cell::v1::CalibrateOverheadCameraRequest& request, bool detach);
  /// The re-check under the lease; exit status 1 when the calibration no longer holds.
  int VerifyCalibration(const cell::v1::VerifyCalibrationRequest& request, bool detach);
  /// Every page, oldest first; `kind` UNSPECIFIED lists all.
  int CalibrationList(cell::v1::CalibrationKind kind);
  int CalibrationShow(const std::string& name);
  /// Under the lease when it is a tool calibration (it sets the controller's tool).
  int CalibrationActivate(const std::string& name);
  int CalibrationDelete(const std::string& name);

  // --- teaching (teach.cpp)
  /// Learns and stores an edge model (no lease: it moves nothing).
  int ModelCreate(const cell::v1::CreateEdgeModelRequest& request);
  int ModelGet(const std::string& name);
  /// Every page, oldest first.
  int ModelList();
  int ModelDelete(const std::string& name);
  /// Locates the model in the scanner's latest profile (fetched first and sent with the
  /// request, so that what is drawn is what was searched): the result, a terminal plot and,
  /// with `png`, a picture of the profile in the laser plane.
  int TeachLocate(cell::v1::LocateEdgeRequest request, const std::string& png);
  /// The teaching operations, started and followed under the lease (`detach`ed if asked), then
  /// their result's figures (or, with --json, the result message).
  int TeachCoarse(const cell::v1::TeachCoarsePathRequest& request, bool detach);
  int TeachFine(const cell::v1::TeachFinePathRequest& request, bool detach);
  /// Manual teaching sessions. Only locate and align move a device (the scanner, the robot) and
  /// take the lease; align is an operation followed as the teaching ones are.
  int SessionCreate(const cell::v1::CreateTeachingSessionRequest& request);
  int SessionGet(const std::string& name);
  int SessionDelete(const std::string& name);
  /// The session's new look, printed; with `png`, drawn with its profile (the scanner's latest,
  /// read while the lease is still held, so that it is the look's unless another holder of a
  /// --lease-id took one meanwhile: then the drawing has the candidates only and says so).
  int SessionLocate(const std::string& name, const std::string& png);
  int SessionChoose(const std::string& name, int candidate_index);
  int SessionAlign(const cell::v1::AlignSensorRequest& request);
  int SessionRecord(const cell::v1::RecordPointRequest& request);
  /// Stores the session's points as a coarse path and prints it.
  int SessionFinish(const cell::v1::FinishTeachingSessionRequest& request);
  int PathGet(const std::string& name);
  /// Every page, oldest first; `kind` UNSPECIFIED lists all.
  int PathList(cell::v1::PathKind kind);
  int PathDelete(const std::string& name);
  /// The path with its poses written to `out` (PathFormat, teach.h).
  int PathExport(const std::string& name, PathFormat format, const std::string& out);

  // --- localisation (part.cpp)
  /// The localisation operations, started and followed under the lease (`detach`ed if asked),
  /// then their result's figures (or, with --json, the result message); a localisation that
  /// fails the quality gate is the operation's error (exit status 1).
  int PartTeachReference(const cell::v1::CreateReferencePartRequest& request, bool detach);
  int PartLocalise(const cell::v1::LocalisePartRequest& request, bool detach);
  int PartBackground(const cell::v1::CaptureTableBackgroundRequest& request, bool detach);
  /// A reference part ("referenceParts/{id}" or the id), or a localisation
  /// ("localisations/{id}").
  int PartShow(const std::string& name);
  /// Every page, oldest first: the reference parts, or (`localisations`) the localisations,
  /// of `reference` only when it is not empty.
  int PartList(bool localisations, const std::string& reference);
  int PartDelete(const std::string& name);
  /// The path moved onto the localised part: printed, or with `out` written there as
  /// `path export --format csv` writes a path.
  int PartTransfer(const std::string& path, const std::string& localisation,
                   const std::string& out);

  // --- execution (run.cpp)
  /// Executes a path under the lease (`detach`ed if asked), showing its progress (the arc
  /// length reached), then the run's summary (or, with --json, the result message); exit 1 when
  /// the operation fails or the run did not succeed. Without `wait` the operation is printed at
  /// once: main.cpp allows that only when the execution outlives cellctl's own lease (`detach`,
  /// or a --lease-id held elsewhere).
  int RunExecute(const cell::v1::ExecutePathRequest& request, bool wait, bool detach);
  /// A run ("runs/{id}" or the id); with `samples` its series too; with `plot` its tracking
  /// error along the path drawn to that PNG file (WriteTrackingErrorPng, run.h).
  int RunShow(const std::string& name, bool samples, const std::string& plot);
  /// Every page, oldest first; of `path` only when it is not empty.
  int RunList(const std::string& path);
  /// StreamTrackingError of `operation` (empty: the execution running): every sample batch as
  /// it comes (s and error), until the execution ends. No lease.
  int RunWatch(const std::string& operation);

  // --- the mock cell
  int SimTruth();
  int SimFault(const cell::v1::InjectRobotFaultRequest& request);
  int SimClock(bool set, const cell::v1::SetSimClockRequest& request);
  int SimStep(std::int64_t cycles);
  int SimSensors();
  int SimPlacePart(const cell::v1::PlacePartRequest& request);
  int SimScannerFault(const cell::v1::InjectScannerFaultRequest& request);

 private:
  void Deadline(grpc::ClientContext& context, double extra_s = 0.0) const;

  // Runs `command` under the control lease: ours for its whole duration, or --lease-id's.
  // A lease lost meanwhile is reported (exit 1) even if the command itself succeeded.
  int WithLease(const std::function<int(const CommandLease&)>& command);

  // A unary call with the deadline (and the lease, if given); prints the response as JSON or
  // with `print`.
  template <typename Stub, typename Request, typename Response, typename Print>
  int Call(Stub& stub,
           grpc::Status (Stub::*method)(grpc::ClientContext*, const Request&, Response*),
           const Request& request, Print print, const CommandLease* lease = nullptr);

  // Watches an operation to its end, showing its progress (text mode, ProgressPrinter); Ctrl-C
  // (SIGINT, SIGTERM) asks the server to cancel it and the watch goes on until it ends. Returns
  // the final operation in `last`, and a non-zero exit status (printed) only when the watch
  // itself failed: whether the operation did is in `last`.
  int Await(const std::string& name, cell::v1::Operation& last);
  // Await, then the outcome (Show); exit status 1 if the operation failed.
  int Follow(const std::string& name, cell::v1::Operation& last);
  // A procedure that moves the robot (a calibration, a teach): `start` under the lease, Await
  // its operation, then its failure (Show, exit 1) or its `Result` message as JSON or with
  // `print` (which returns the exit status).
  template <typename Result, typename Stub, typename Request, typename Response, typename Print>
  int RunProcedure(Stub& stub,
                   grpc::Status (Stub::*start)(grpc::ClientContext*, const Request&, Response*),
                   const Request& request, bool detach, Print print);
  int Show(const cell::v1::Operation& op);

  Options options_;
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<cell::v1::CellService::Stub> cell_;
  std::unique_ptr<cell::v1::RobotService::Stub> robot_;
  std::unique_ptr<cell::v1::SensorService::Stub> sensor_;
  std::unique_ptr<cell::v1::OperationsService::Stub> ops_;
  std::unique_ptr<cell::v1::SimService::Stub> sim_;
  std::unique_ptr<cell::v1::CalibrationService::Stub> calibration_;
  std::unique_ptr<cell::v1::TeachingService::Stub> teaching_;
  std::unique_ptr<cell::v1::LocalisationService::Stub> localisation_;
  std::unique_ptr<cell::v1::ExecutionService::Stub> execution_;
  std::unique_ptr<grpc::health::v1::Health::Stub> health_;
};

template <typename Stub, typename Request, typename Response, typename Print>
int Client::Call(Stub& stub,
                 grpc::Status (Stub::*method)(grpc::ClientContext*, const Request&, Response*),
                 const Request& request, Print print, const CommandLease* lease) {
  grpc::ClientContext context;
  Deadline(context);
  if (lease != nullptr) lease->Attach(context);
  Response response;
  const auto status = (stub.*method)(&context, request, &response);
  if (!status.ok()) return Fail(status);
  if (options_.json) {
    PrintJson(response);
  } else {
    print(response);
  }
  return kExitOk;
}

template <typename Result, typename Stub, typename Request, typename Response, typename Print>
int Client::RunProcedure(Stub& stub,
                         grpc::Status (Stub::*start)(grpc::ClientContext*, const Request&,
                                                     Response*),
                         const Request& request, bool detach, Print print) {
  return WithLease([&](const CommandLease& lease) {
    grpc::ClientContext context;
    Deadline(context);
    lease.Attach(context, detach);
    Response response;
    if (const auto status = (stub.*start)(&context, request, &response); !status.ok()) {
      return Fail(status);
    }
    // The lease is held until the procedure is over: it ending would stop and cancel it.
    cell::v1::Operation last;
    if (const int code = Await(response.operation().name(), last); code != kExitOk) return code;
    if (last.has_error()) return Show(last);
    Result result;
    if (!last.response().UnpackTo(&result)) {
      return Complain(last.name() + " answered a " + last.response().type_url() + ", not a " +
                          Result::descriptor()->full_name(),
                      kExitServerError);
    }
    if (options_.json) {
      PrintJson(result);
      return kExitOk;
    }
    std::cout << "operation      " << last.name() << "  " << last.metadata().kind() << "  "
              << SecondsText(last.metadata().end_time() - last.metadata().create_time()) << "\n";
    return print(result);
  });
}

}  // namespace cellctl
