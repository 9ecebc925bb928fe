#pragma once

// cellctl's commands: one method per command line, each returning the process exit status
// (output.h). Commands that move the robot or change a device run holding the control lease
// (WithLease) for their whole duration; reads never take it.

#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>

#include <grpcpp/grpcpp.h>

#include "cell/v1/cell_service.grpc.pb.h"
#include "cell/v1/operations_service.grpc.pb.h"
#include "cell/v1/robot_service.grpc.pb.h"
#include "cell/v1/sensor_service.grpc.pb.h"
#include "cell/v1/sim_service.grpc.pb.h"
#include "grpc/health/v1/health.grpc.pb.h"
#include "lease_keeper.h"
#include "output.h"
#include "scan_writer.h"

namespace cellctl {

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

  // Watches an operation to its end, printing progress (text mode), then the outcome. Returns
  // the final operation in `last`; exit status 1 if it failed.
  int Follow(const std::string& name, cell::v1::Operation& last);
  int Show(const cell::v1::Operation& op);

  Options options_;
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<cell::v1::CellService::Stub> cell_;
  std::unique_ptr<cell::v1::RobotService::Stub> robot_;
  std::unique_ptr<cell::v1::SensorService::Stub> sensor_;
  std::unique_ptr<cell::v1::OperationsService::Stub> ops_;
  std::unique_ptr<cell::v1::SimService::Stub> sim_;
  std::unique_ptr<grpc::health::v1::Health::Stub> health_;
};

}  // namespace cellctl
