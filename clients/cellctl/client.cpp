#include "client.h"

#include <signal.h>
#include <unistd.h>

#include <atomic>
#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <fstream>
#include <functional>
#include <iostream>
#include <mutex>
#include <thread>

#include <fmt/format.h>
#include <google/protobuf/util/time_util.h>

namespace cellctl {

namespace v1 = cell::v1;
using google::protobuf::util::TimeUtil;
using std::chrono::milliseconds;
using std::chrono::steady_clock;

namespace {

std::atomic<bool> g_interrupted{false};

extern "C" void OnInterrupt(int) { g_interrupted = true; }

// While alive, SIGINT and SIGTERM set a flag instead of ending the process, so that a command
// that runs until interrupted (lease hold, scanner record) can end cleanly: release the lease,
// close its file. With `on_interrupt`, a thread of the guard calls it once at the first signal
// (to cancel a call or an operation) and gives the signals back their previous handling, so
// that a second Ctrl-C ends the process as usual.
class InterruptGuard {
 public:
  explicit InterruptGuard(std::function<void()> on_interrupt = nullptr) {
    g_interrupted = false;
    struct sigaction action = {};
    action.sa_handler = OnInterrupt;
    sigemptyset(&action.sa_mask);
    sigaction(SIGINT, &action, &old_int_);
    sigaction(SIGTERM, &action, &old_term_);
    if (on_interrupt) {
      watcher_ = std::thread([this, on_interrupt = std::move(on_interrupt)] {
        std::unique_lock lock(mutex_);
        while (!done_) {
          if (g_interrupted) {
            RestoreSignals();
            lock.unlock();
            on_interrupt();
            return;
          }
          stop_.wait_for(lock, milliseconds(20));
        }
      });
    }
  }
  ~InterruptGuard() {
    {
      std::lock_guard lock(mutex_);
      done_ = true;
    }
    stop_.notify_all();
    if (watcher_.joinable()) watcher_.join();
    RestoreSignals();
  }
  InterruptGuard(const InterruptGuard&) = delete;
  InterruptGuard& operator=(const InterruptGuard&) = delete;

  bool interrupted() const { return g_interrupted; }

 private:
  void RestoreSignals() {
    sigaction(SIGINT, &old_int_, nullptr);
    sigaction(SIGTERM, &old_term_, nullptr);
  }

  struct sigaction old_int_ = {};
  struct sigaction old_term_ = {};
  std::mutex mutex_;
  std::condition_variable stop_;
  bool done_ = false;
  std::thread watcher_;
};

}  // namespace

std::string DefaultClientName() {
  char host[256] = {};
  if (gethostname(host, sizeof(host) - 1) != 0 || host[0] == '\0') return "cellctl";
  return std::string("cellctl@") + host;
}

Client::Client(const Options& options)
    : options_(options),
      channel_(grpc::CreateChannel(options.address, grpc::InsecureChannelCredentials())),
      cell_(v1::CellService::NewStub(channel_)),
      robot_(v1::RobotService::NewStub(channel_)),
      sensor_(v1::SensorService::NewStub(channel_)),
      ops_(v1::OperationsService::NewStub(channel_)),
      sim_(v1::SimService::NewStub(channel_)),
      calibration_(v1::CalibrationService::NewStub(channel_)),
      teaching_(v1::TeachingService::NewStub(channel_)),
      localisation_(v1::LocalisationService::NewStub(channel_)),
      execution_(v1::ExecutionService::NewStub(channel_)),
      health_(grpc::health::v1::Health::NewStub(channel_)) {
  if (options_.client_name.empty()) options_.client_name = DefaultClientName();
}

void Client::Deadline(grpc::ClientContext& context, double extra_s) const {
  context.set_deadline(
      std::chrono::system_clock::now() +
      milliseconds(static_cast<long>(std::lround((options_.timeout_s + extra_s) * 1000.0))));
}

int Client::WithLease(const std::function<int(const CommandLease&)>& command) {
  if (!options_.lease_id.empty()) return command(CommandLease(options_.lease_id, nullptr));
  grpc::Status status;
  const auto grant_timeout = milliseconds(std::lround(options_.timeout_s * 1000.0));
  std::unique_ptr<LeaseKeeper> keeper =
      LeaseKeeper::Acquire(*cell_, options_.client_name, grant_timeout, status);
  if (!keeper) return Fail(status);
  const int code = command(CommandLease(keeper->lease_id(), keeper.get()));
  const grpc::Status released = keeper->Release();
  if (!released.ok()) {
    std::cerr << "cellctl: the control lease was lost while the command ran\n";
    const int lost = Fail(released);
    return code != kExitOk ? code : lost;
  }
  return code;
}

int Client::Show(const v1::Operation& op) {
  if (options_.json) {
    PrintJson(op);
  } else {
    PrintOperation(op);
  }
  return op.has_error() ? Fail(op.error()) : kExitOk;
}

int Client::Await(const std::string& name, v1::Operation& last) {
  grpc::ClientContext context;
  v1::WatchOperationRequest request;
  request.set_name(name);
  auto reader = ops_->WatchOperation(&context, request);
  // Ctrl-C asks the server to cancel the operation; the watch then sees it end CANCELLED (the
  // lease is released only after that, by the caller).
  InterruptGuard interrupt([this, &name] {
    // On a terminal, below the progress line.
    std::cerr << (isatty(fileno(stderr)) != 0 ? "\n" : "") << "cellctl: cancelling " << name
              << " (Ctrl-C again to quit at once)\n";
    grpc::ClientContext cancel_context;
    Deadline(cancel_context);
    v1::CancelOperationRequest cancel;
    cancel.set_name(name);
    v1::CancelOperationResponse response;
    if (const auto status = ops_->CancelOperation(&cancel_context, cancel, &response);
        !status.ok()) {
      Fail(status);
    }
  });
  std::optional<ProgressPrinter> progress;
  if (!options_.json) progress.emplace(std::cout);
  v1::WatchOperationResponse message;
  while (reader->Read(&message)) {
    last = message.operation();
    if (progress) progress->Update(last.metadata());
  }
  if (progress) progress->Finish();
  const auto status = reader->Finish();
  return status.ok() ? kExitOk : Fail(status);
}

int Client::Follow(const std::string& name, v1::Operation& last) {
  if (const int code = Await(name, last); code != kExitOk) return code;
  return Show(last);
}

// --- the cell ---------------------------------------------------------------------------------

int Client::Info() {
  return Call(*cell_, &v1::CellService::Stub::GetCellInfo, v1::GetCellInfoRequest(),
              [](const v1::GetCellInfoResponse& response) {
                const auto& info = response.info();
                std::cout << "server version  " << info.server_version() << "\n"
                          << "cell kind       " << v1::CellKind_Name(info.cell_kind()) << "\n"
                          << "database        " << info.database_path() << " (schema v"
                          << info.database_schema_version() << ")\n"
                          << "started         " << TimeText(info.start_time()) << "\n"
                          << "drivers         " << (info.drivers().empty() ? "(none)" : "") << "\n";
                for (const auto& d : info.drivers()) {
                  std::cout << "  " << d.id() << "  " << d.type() << "  " << d.model() << "  "
                            << v1::LifecycleState_Name(d.state()) << " " << d.fault_reason()
                            << "\n";
                }
              });
}

int Client::State() {
  return Call(
      *cell_, &v1::CellService::Stub::GetCellState, v1::GetCellStateRequest(),
      [](const v1::GetCellStateResponse& response) {
        const auto& s = response.state();
        std::cout << "mode              " << v1::CellMode_Name(s.mode()) << "\n"
                  << "motion operation  "
                  << (s.motion_operation().empty() ? "(none)" : s.motion_operation()) << "\n"
                  << "running           " << s.running_operations_size() << "\n";
        for (const auto& name : s.running_operations()) std::cout << "  " << name << "\n";
        std::cout << "device holds      " << (s.device_holds().empty() ? "(none)" : "") << "\n";
        for (const auto& hold : s.device_holds()) {
          std::cout << "  " << hold.device() << ": " << hold.operation() << "\n";
        }
        PrintLease(s);
      });
}

int Client::Health() {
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
  return response.status() == grpc::health::v1::HealthCheckResponse::SERVING ? kExitOk
                                                                             : kExitServerError;
}

int Client::Backup(const std::string& id) {
  grpc::ClientContext context;
  Deadline(context);
  v1::BackupDatabaseRequest request;
  request.set_backup_id(id);
  v1::BackupDatabaseResponse response;
  auto status = cell_->BackupDatabase(&context, request, &response);
  if (!status.ok()) return Fail(status);
  return Show(response.operation());
}

int Client::LeaseHold(double seconds) {
  if (!options_.lease_id.empty()) {
    return Complain("lease hold takes a lease of its own; drop --lease-id", kExitUsage);
  }
  InterruptGuard interrupt;
  grpc::Status status;
  const auto grant_timeout = milliseconds(std::lround(options_.timeout_s * 1000.0));
  std::unique_ptr<LeaseKeeper> keeper =
      LeaseKeeper::Acquire(*cell_, options_.client_name, grant_timeout, status);
  if (!keeper) return Fail(status);
  if (options_.json) {
    v1::KeepControlResponse grant;
    grant.set_lease_id(keeper->lease_id());
    *grant.mutable_lease_timeout() = TimeUtil::MillisecondsToDuration(keeper->timeout().count());
    std::cout << JsonLine(grant) << std::endl;
  } else {
    std::cout << "lease " << keeper->lease_id() << " granted to " << options_.client_name
              << " (timeout " << keeper->timeout().count() << " ms); holding "
              << (seconds > 0 ? fmt::format("for {} s", seconds) : "until interrupted")
              << std::endl;
  }
  const auto until = steady_clock::now() + std::chrono::duration<double>(seconds);
  while (!interrupt.interrupted() && (seconds <= 0 || steady_clock::now() < until) &&
         !keeper->Lost()) {
    std::this_thread::sleep_for(milliseconds(10));
  }
  const std::uint64_t heartbeats = keeper->heartbeats();
  const grpc::Status released = keeper->Release();
  if (!released.ok()) {
    std::cerr << "cellctl: the control lease was lost\n";
    return Fail(released);
  }
  if (!options_.json) {
    std::cout << "lease released after " << heartbeats << " heartbeats" << std::endl;
  }
  return kExitOk;
}

int Client::LeaseStatus() {
  grpc::ClientContext context;
  Deadline(context);
  v1::GetCellStateResponse response;
  const auto status = cell_->GetCellState(&context, {}, &response);
  if (!status.ok()) return Fail(status);
  if (options_.json) {
    v1::CellState lease;
    if (response.state().has_lease()) *lease.mutable_lease() = response.state().lease();
    if (response.state().has_last_lease_end()) {
      *lease.mutable_last_lease_end() = response.state().last_lease_end();
    }
    google::protobuf::util::JsonPrintOptions print;
    std::string out;
    print.add_whitespace = true;
    (void)google::protobuf::util::MessageToJsonString(lease, &out, print);
    std::cout << out;
  } else {
    PrintLease(response.state());
  }
  return kExitOk;
}

// --- operations -------------------------------------------------------------------------------

int Client::List(const std::string& filter, int page_size) {
  v1::ListOperationsRequest request;
  request.set_filter(filter);
  request.set_page_size(page_size);
  v1::ListOperationsResponse all;
  do {
    grpc::ClientContext context;
    Deadline(context);
    v1::ListOperationsResponse page;
    auto status = ops_->ListOperations(&context, request, &page);
    if (!status.ok()) return Fail(status);
    for (auto& op : *page.mutable_operations()) *all.add_operations() = std::move(op);
    request.set_page_token(page.next_page_token());
  } while (!request.page_token().empty());
  if (options_.json) {
    PrintJson(all);
    return kExitOk;
  }
  if (all.operations().empty()) std::cout << "(no operations)\n";
  for (const auto& op : all.operations()) PrintOperation(op);
  return kExitOk;
}

int Client::Get(const std::string& name) {
  grpc::ClientContext context;
  Deadline(context);
  v1::GetOperationRequest request;
  request.set_name(name);
  v1::GetOperationResponse response;
  auto status = ops_->GetOperation(&context, request, &response);
  if (!status.ok()) return Fail(status);
  return Show(response.operation());
}

int Client::Wait(const std::string& name, double for_s) {
  grpc::ClientContext context;
  Deadline(context, for_s);
  v1::WaitOperationRequest request;
  request.set_name(name);
  *request.mutable_timeout() = TimeUtil::MillisecondsToDuration(std::llround(for_s * 1000.0));
  v1::WaitOperationResponse response;
  auto status = ops_->WaitOperation(&context, request, &response);
  if (!status.ok()) return Fail(status);
  return Show(response.operation());
}

int Client::Watch(const std::string& name) {
  grpc::ClientContext context;
  v1::WatchOperationRequest request;
  request.set_name(name);
  auto reader = ops_->WatchOperation(&context, request);
  v1::WatchOperationResponse message;
  v1::Operation last;
  while (reader->Read(&message)) {
    last = message.operation();
    if (options_.json) {
      std::cout << JsonLine(message) << "\n" << std::flush;
    } else {
      std::cout << last.metadata().stage() << " " << last.metadata().progress_percent() << "%\n"
                << std::flush;
    }
  }
  auto status = reader->Finish();
  if (!status.ok()) return Fail(status);
  if (!options_.json) PrintOperation(last);
  return last.has_error() ? Fail(last.error()) : kExitOk;
}

int Client::Cancel(const std::string& name) {
  grpc::ClientContext context;
  Deadline(context);
  v1::CancelOperationRequest request;
  request.set_name(name);
  v1::CancelOperationResponse response;
  auto status = ops_->CancelOperation(&context, request, &response);
  if (!status.ok()) return Fail(status);
  return Show(response.operation());
}

// --- the robot --------------------------------------------------------------------------------

int Client::RobotState() {
  return Call(*robot_, &v1::RobotService::Stub::GetRobotState, v1::GetRobotStateRequest(),
              [](const v1::GetRobotStateResponse& r) {
                PrintRobotState(r.state());
                std::cout << "settle     " << SecondsText(r.settle_time()) << "\n";
              });
}

int Client::RobotStream(std::int64_t count, int decimation) {
  grpc::ClientContext context;
  v1::StreamRobotStateRequest request;
  request.set_max_messages(count);
  request.set_decimation(decimation);
  auto reader = robot_->StreamRobotState(&context, request);
  v1::StreamRobotStateResponse message;
  while (reader->Read(&message)) std::cout << JsonLine(message) << "\n" << std::flush;
  const auto status = reader->Finish();
  return status.ok() ? kExitOk : Fail(status);
}

int Client::RobotMove(const v1::MoveToRequest& request, bool wait, bool detach) {
  return WithLease([&](const CommandLease& lease) {
    grpc::ClientContext context;
    Deadline(context);
    lease.Attach(context, detach);
    v1::MoveToResponse response;
    const auto status = robot_->MoveTo(&context, request, &response);
    if (!status.ok()) return Fail(status);
    if (!wait) return Show(response.operation());
    // The lease is held until the move is over: it ending would stop the robot.
    v1::Operation last;
    const int code = Follow(response.operation().name(), last);
    v1::MoveToResult result;
    if (code == kExitOk && !options_.json && last.response().UnpackTo(&result)) {
      std::cout << "reached    position error " << result.position_error_mm() << " mm\n";
      PrintRobotState(result.final_state());
    }
    return code;
  });
}

int Client::RobotJog(const v1::JogRequest& request, double duration_s) {
  return WithLease([&](const CommandLease& lease) {
    const auto jog = [&](v1::JogResponse& response) {
      grpc::ClientContext context;
      Deadline(context);
      lease.Attach(context);
      return robot_->Jog(&context, request, &response);
    };
    const auto stop = [&](v1::StopResponse& response) {
      grpc::ClientContext context;
      Deadline(context);
      return robot_->Stop(&context, {}, &response);
    };
    // Hold-to-run: the robot ramps to rest `hold` after the last jog, so refresh well inside it.
    const milliseconds hold(request.hold_ms() > 0 ? request.hold_ms() : 200);
    const milliseconds period = std::min(milliseconds(100), std::max(milliseconds(1), hold / 2));
    const auto start = steady_clock::now();
    v1::JogResponse jogged;
    if (const auto status = jog(jogged); !status.ok()) return Fail(status);
    int jogs = 1;
    int code = kExitOk;
    if (duration_s > 0) {
      const auto end = start + std::chrono::duration<double>(duration_s);
      for (auto next = start + period; next < end; next += period) {
        std::this_thread::sleep_until(next);
        // Stopped by someone else (Stop, a protective stop, a limit): do not start it again.
        grpc::ClientContext context;
        Deadline(context);
        v1::GetRobotStateResponse now;
        if (const auto status = robot_->GetRobotState(&context, {}, &now); !status.ok()) {
          code = Fail(status);
          break;
        }
        if (now.state().mode() != v1::ROBOT_MODE_JOGGING) {
          // COMPLETED: the jog's own hold (cell time) ran out, e.g. on a simulated clock
          // faster than real time; anything else is a stop, a fault or a limit.
          code = Complain(
              now.state().motion_status() == v1::MOTION_STATUS_COMPLETED
                  ? "the jog's hold of " + std::to_string(hold.count()) +
                        " ms (cell time) ran out before its refresh; on a cell clock faster "
                        "than real time give a longer --hold-ms"
                  : "the jog was interrupted: the robot is " +
                        v1::RobotMode_Name(now.state().mode()) + " (" +
                        v1::MotionStatus_Name(now.state().motion_status()) + ")",
              kExitServerError);
          break;
        }
        if (const auto status = jog(jogged); !status.ok()) {
          code = Fail(status);
          break;
        }
        ++jogs;
      }
      if (code == kExitOk) std::this_thread::sleep_until(end);  // the last jog holds till then
    } else {
      std::this_thread::sleep_for(hold);  // the one jog runs its hold out
    }
    v1::StopResponse stopped;
    const auto status = stop(stopped);
    if (code != kExitOk) return code;
    if (!status.ok()) return Fail(status);
    if (options_.json) {
      PrintJson(stopped);
    } else {
      const double elapsed = std::chrono::duration<double>(steady_clock::now() - start).count();
      std::cout << "jogged     " << jogs << " command(s) over " << elapsed << " s, then stopped\n";
      PrintRobotState(stopped.state());
    }
    return kExitOk;
  });
}

int Client::RobotStop() {
  // Always allowed: never takes the lease (another client may hold it).
  return Call(*robot_, &v1::RobotService::Stub::Stop, v1::StopRequest(),
              [](const v1::StopResponse& r) {
                if (!r.cancelled_operation().empty()) {
                  std::cout << "cancelled " << r.cancelled_operation() << "\n";
                }
                PrintRobotState(r.state());
              });
}

int Client::RobotReset() {
  return WithLease([&](const CommandLease& lease) {
    return Call(
        *robot_, &v1::RobotService::Stub::ResetProtectiveStop, v1::ResetProtectiveStopRequest(),
        [](const v1::ResetProtectiveStopResponse& r) { PrintRobotState(r.state()); }, &lease);
  });
}

int Client::RobotTool(const v1::SetToolRequest& request) {
  return WithLease([&](const CommandLease& lease) {
    return Call(
        *robot_, &v1::RobotService::Stub::SetTool, request,
        [](const v1::SetToolResponse& r) { PrintRobotState(r.state()); }, &lease);
  });
}

// --- the sensors ------------------------------------------------------------------------------

int Client::ScannerProfile() {
  return Call(*sensor_, &v1::SensorService::Stub::GetLatestProfile, v1::GetLatestProfileRequest(),
              [](const v1::GetLatestProfileResponse& r) {
                PrintProfile(r.profile());
                std::cout << "mode       " << v1::ScannerMode_Name(r.mode()) << "\n";
              });
}

int Client::ScannerStart(double rate_hz) {
  v1::StartProfileScannerRequest request;
  request.set_rate_hz(rate_hz);
  return WithLease([&](const CommandLease& lease) {
    return Call(
        *sensor_, &v1::SensorService::Stub::StartProfileScanner, request,
        [](const v1::StartProfileScannerResponse& r) {
          std::cout << v1::ScannerMode_Name(r.mode()) << "\n";
        },
        &lease);
  });
}

int Client::ScannerStop() {
  return WithLease([&](const CommandLease& lease) {
    return Call(
        *sensor_, &v1::SensorService::Stub::StopProfileScanner, v1::StopProfileScannerRequest(),
        [](const v1::StopProfileScannerResponse& r) {
          std::cout << v1::ScannerMode_Name(r.mode()) << "\n";
        },
        &lease);
  });
}

int Client::ScannerTrigger(bool wait_for_pose) {
  v1::TriggerProfileRequest request;
  request.set_wait_for_pose(wait_for_pose);
  return WithLease([&](const CommandLease& lease) {
    grpc::ClientContext context;
    // The latched pose comes 0.2 to 1 s after the exposure, more on a slow link.
    Deadline(context, wait_for_pose ? kPoseWaitS : 0.0);
    lease.Attach(context);
    v1::TriggerProfileResponse response;
    const auto status = sensor_->TriggerProfile(&context, request, &response);
    if (!status.ok()) return Fail(status);
    if (options_.json) {
      PrintJson(response);
    } else {
      PrintProfile(response.profile());
      if (response.has_latched_pose()) PrintLatchedPose(response.latched_pose());
    }
    return kExitOk;
  });
}

namespace {

bool OpenOutput(const std::string& path, std::ofstream& file) {
  file.open(path, std::ios::trunc);
  return static_cast<bool>(file);
}

void PrintRecorded(const ScanWriter& writer, const std::string& path) {
  std::cout << "wrote " << writer.rows() << " profiles to " << path;
  if (writer.rows() > 0) {
    std::cout << " (sequences " << writer.first_sequence() << ".." << writer.last_sequence() << ", "
              << writer.missing_poses() << " without pose, " << writer.gaps()
              << " missing sequence numbers)";
  }
  std::cout << "\n";
}

}  // namespace

int Client::ScannerRecord(const std::string& path, std::int64_t count, ScanFormat format) {
  std::ofstream file;
  if (!OpenOutput(path, file)) return Complain("cannot write " + path, kExitServerError);
  ScanWriter writer(file, format);
  grpc::ClientContext context;
  InterruptGuard interrupt([&context] { context.TryCancel(); });
  v1::StreamScanRequest request;
  request.set_max_messages(count);
  auto reader = sensor_->StreamScan(&context, request);
  v1::StreamScanResponse sample;
  while (reader->Read(&sample)) writer.Write(sample);
  const auto status = reader->Finish();
  file.close();
  if (!file) return Complain("cannot write " + path, kExitServerError);
  const bool interrupted = interrupt.interrupted() && status.error_code() == grpc::CANCELLED;
  if (!status.ok() && !interrupted) {
    PrintRecorded(writer, path);
    return Fail(status);
  }
  PrintRecorded(writer, path);
  return kExitOk;
}

int Client::ScannerScan(const v1::ScanRequest& request, const std::string& path, ScanFormat format,
                        bool detach) {
  return WithLease([&](const CommandLease& lease) {
    // With --out: StreamScan first, so that the scan's first profile finds the reader open.
    std::ofstream file;
    if (!path.empty() && !OpenOutput(path, file)) {
      return Complain("cannot write " + path, kExitServerError);
    }
    std::optional<ScanWriter> writer;
    grpc::ClientContext stream_context;
    std::unique_ptr<grpc::ClientReader<v1::StreamScanResponse>> reader;
    std::mutex mutex;
    std::condition_variable written;
    std::thread recorder;
    grpc::Status stream_status;
    bool stream_ended = false;
    if (!path.empty()) {
      writer.emplace(file, format);
      reader = sensor_->StreamScan(&stream_context, v1::StreamScanRequest());
      recorder = std::thread([&] {
        v1::StreamScanResponse sample;
        while (reader->Read(&sample)) {
          std::lock_guard lock(mutex);
          writer->Write(sample);
          written.notify_all();
        }
        const grpc::Status status = reader->Finish();
        std::lock_guard lock(mutex);
        stream_status = status;
        stream_ended = true;
        written.notify_all();
      });
      // The server opens the reader when the call arrives; give it that moment.
      std::this_thread::sleep_for(milliseconds(100));
    }
    const auto stop_recording = [&] {
      if (!recorder.joinable()) return;
      stream_context.TryCancel();
      recorder.join();
      file.close();
    };

    grpc::ClientContext context;
    Deadline(context);
    lease.Attach(context, detach);
    v1::ScanResponse response;
    if (const auto status = sensor_->Scan(&context, request, &response); !status.ok()) {
      stop_recording();
      return Fail(status);
    }
    v1::Operation last;
    const int code = Follow(response.operation().name(), last);
    v1::ScanResult result;
    const bool finished = code == kExitOk && last.response().UnpackTo(&result);
    if (finished && writer && result.profile_count() > 0) {
      std::unique_lock lock(mutex);
      written.wait_for(lock, std::chrono::duration<double>(options_.timeout_s + kPoseWaitS), [&] {
        return stream_ended ||
               (writer->rows() > 0 && writer->last_sequence() >= result.last_sequence());
      });
    }
    stop_recording();
    if (code != kExitOk) return code;
    if (!options_.json) {
      std::cout << "scanned    " << result.profile_count() << " profiles (sequences "
                << result.first_sequence() << ".." << result.last_sequence() << "), "
                << result.unpaired_count() << " without pose, " << result.dropped_count()
                << " dropped by the scanner, in " << SecondsText(result.duration()) << "\n";
    }
    if (!writer) return kExitOk;
    if (!file) return Complain("cannot write " + path, kExitServerError);
    PrintRecorded(*writer, path);
    if (stream_ended && !stream_status.ok() &&
        stream_status.error_code() != grpc::StatusCode::CANCELLED) {
      return Fail(stream_status);
    }
    if (result.profile_count() > 0 &&
        (writer->rows() == 0 || writer->first_sequence() > result.first_sequence() ||
         writer->last_sequence() < result.last_sequence())) {
      return Complain("the recording misses profiles of the scan (" +
                          std::to_string(result.first_sequence()) + ".." +
                          std::to_string(result.last_sequence()) + ")",
                      kExitServerError);
    }
    return kExitOk;
  });
}

int Client::CameraSnapshot(const std::string& id, const std::string& out) {
  v1::GetCameraImageRequest request;
  request.set_camera_id(id);
  grpc::ClientContext context;
  Deadline(context, 30.0);
  v1::GetCameraImageResponse response;
  const auto status = sensor_->GetCameraImage(&context, request, &response);
  if (!status.ok()) return Fail(status);
  std::ofstream file(out, std::ios::binary | std::ios::trunc);
  file.write(response.png_data().data(), static_cast<std::streamsize>(response.png_data().size()));
  file.close();
  if (!file) return Complain("cannot write " + out, kExitServerError);
  std::cout << "wrote " << out << "  (camera " << response.camera_id() << ", "
            << response.width_px() << "x" << response.height_px() << " px, frame "
            << response.sequence() << ", t = " << SecondsText(response.cell_time()) << ")\n";
  return kExitOk;
}

// --- the mock cell ----------------------------------------------------------------------------

int Client::SimTruth() {
  return Call(*sim_, &v1::SimService::Stub::GetRobotTruth, v1::GetRobotTruthRequest(),
              [](const v1::GetRobotTruthResponse& r) {
                std::cout << "true flange      " << PoseText(r.true_base_wrist_pose()) << "\n"
                          << "reported flange  " << PoseText(r.reported_state().base_wrist_pose())
                          << "\n"
                          << "true tool tip    " << PoseText(r.true_base_tool_pose()) << "\n"
                          << "flange error     " << r.flange_position_error_mm() << " mm\n";
              });
}

int Client::SimFault(const v1::InjectRobotFaultRequest& request) {
  return Call(*sim_, &v1::SimService::Stub::InjectRobotFault, request,
              [](const v1::InjectRobotFaultResponse& r) { PrintRobotState(r.state()); });
}

namespace {

void PrintClock(const v1::SimClock& c) {
  std::cout << "time " << SecondsText(c.cell_time()) << ", " << c.cycles() << " cycles, "
            << (c.free_running() ? std::string("free-running")
                : c.real_time_factor() == 0.0
                    ? std::string("paused")
                    : std::to_string(c.real_time_factor()) + " x real time")
            << "\n";
}

}  // namespace

int Client::SimClock(bool set, const v1::SetSimClockRequest& request) {
  if (!set) {
    return Call(*sim_, &v1::SimService::Stub::GetSimClock, v1::GetSimClockRequest(),
                [](const v1::GetSimClockResponse& r) { PrintClock(r.clock()); });
  }
  return Call(*sim_, &v1::SimService::Stub::SetSimClock, request,
              [](const v1::SetSimClockResponse& r) { PrintClock(r.clock()); });
}

int Client::SimStep(std::int64_t cycles) {
  v1::StepSimClockRequest request;
  request.set_cycles(cycles);
  return Call(*sim_, &v1::SimService::Stub::StepSimClock, request,
              [](const v1::StepSimClockResponse& r) { PrintClock(r.clock()); });
}

int Client::SimSensors() {
  return Call(*sim_, &v1::SimService::Stub::GetSensorTruth, v1::GetSensorTruthRequest(),
              [](const v1::GetSensorTruthResponse& r) {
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
                  std::cout << "camera " << c.camera_id() << "  " << PoseText(c.world_camera_pose())
                            << "\n  " << k.width_px() << "x" << k.height_px() << " px, f "
                            << k.fx_px() << " px, c (" << k.cx_px() << ", " << k.cy_px() << "), k1 "
                            << k.k1() << " k2 " << k.k2() << " k3 " << k.k3() << "\n";
                }
              });
}

int Client::SimPlacePart(const v1::PlacePartRequest& request) {
  return Call(*sim_, &v1::SimService::Stub::PlacePart, request,
              [&](const v1::PlacePartResponse& r) {
                if (request.has_random_seed()) {
                  std::cout << "seed             " << request.random_seed() << "\n";
                }
                std::cout << "T_world_part     " << PoseText(r.world_part_pose()) << "\n";
              });
}

int Client::SimScannerFault(const v1::InjectScannerFaultRequest& request) {
  return Call(*sim_, &v1::SimService::Stub::InjectScannerFault, request,
              [](const v1::InjectScannerFaultResponse&) { std::cout << "injected\n"; });
}

}  // namespace cellctl
