// cellctl: command-line client of the cell server.
//
//   cellctl [--address host:port] [--json] [--timeout-s N] <command>
//   commands: info | state | health | backup [--id ID] |
//             ops list [--filter F] [--page-size N] | ops get NAME | ops wait NAME [--for-s N] |
//             ops watch NAME | ops cancel NAME
//
// Exit status: 0 on success, 1 when the server answered with an error (printed to stderr with its
// code, reason and field), 2 on bad usage, 3 when the server cannot be reached.

#include <chrono>
#include <iostream>
#include <string>

#include <google/protobuf/util/json_util.h>
#include <google/protobuf/util/time_util.h>
#include <grpcpp/grpcpp.h>
#include <CLI/CLI.hpp>

#include "cell/v1/cell_service.grpc.pb.h"
#include "cell/v1/operation.grpc.pb.h"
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

class Client {
 public:
  explicit Client(const Options& options)
      : options_(options),
        channel_(grpc::CreateChannel(options.address, grpc::InsecureChannelCredentials())),
        cell_(cell::v1::CellService::NewStub(channel_)),
        ops_(cell::v1::OperationsService::NewStub(channel_)),
        health_(grpc::health::v1::Health::NewStub(channel_)) {}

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

  try {
    cli.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return cli.exit(e) == 0 ? 0 : 2;
  }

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
  return 2;
}
