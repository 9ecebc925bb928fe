// cell-server: owns the cell's hardware and database and serves the cell.v1 API over gRPC.
//
// Shutdown: SIGINT or SIGTERM sets health to NOT_SERVING, refuses new calls, cancels running
// operations, gives in-flight calls `shutdown_drain_ms` to finish, and exits 0.

#include <fcntl.h>
#include <signal.h>
#include <unistd.h>

#include <cerrno>

#include <filesystem>
#include <fstream>
#include <iostream>

#include <spdlog/spdlog.h>

#include "cellsrv/api/server.h"
#include "cellsrv/api/sim_service.h"
#include "cellsrv/app/config.h"
#include "cellsrv/cell/cell.h"
#include "cellsrv/mock/mock_hardware.h"
#include "cellsrv/storage/database.h"

namespace {

// Self-pipe: the handler may run on any thread (gRPC starts threads before main), so it only
// writes the signal number where the main thread waits for it.
int g_signal_pipe[2] = {-1, -1};

void OnStopSignal(int signal_number) {
  const int saved_errno = errno;
  const char byte = static_cast<char>(signal_number);
  [[maybe_unused]] const auto written = write(g_signal_pipe[1], &byte, 1);
  errno = saved_errno;
}

void InstallStopSignalHandlers() {
  if (pipe2(g_signal_pipe, O_CLOEXEC) != 0) throw std::runtime_error("cannot create signal pipe");
  struct sigaction action {};
  action.sa_handler = OnStopSignal;
  sigemptyset(&action.sa_mask);
  action.sa_flags = SA_RESTART;
  sigaction(SIGINT, &action, nullptr);
  sigaction(SIGTERM, &action, nullptr);
}

int WaitForStopSignal() {
  char byte = 0;
  while (read(g_signal_pipe[0], &byte, 1) != 1) {
    if (errno != EINTR) throw std::runtime_error("cannot read signal pipe");
  }
  return byte;
}

int Run(const cellsrv::app::ServerConfig& config) {
  spdlog::set_level(spdlog::level::from_str(config.log_level));
  const auto kind = cellsrv::ParseCellKind(config.cell_kind);
  if (kind == cellsrv::CellKind::kHardware) {
    spdlog::error("cell kind 'hardware' has no drivers in this build; use 'mock'");
    return 2;
  }

  InstallStopSignalHandlers();

  std::filesystem::create_directories(config.data_dir);
  const auto db_path = (std::filesystem::path(config.data_dir) / "cell.sqlite3").string();
  auto database = cellsrv::storage::Database::Open(db_path);
  const auto mock_config = config.mock_cell_config.empty()
                               ? cellsrv::sim::MockCellConfig{}
                               : cellsrv::sim::LoadMockCellConfig(config.mock_cell_config);
  auto hardware = std::make_unique<cellsrv::MockHardware>(mock_config);
  cellsrv::sim::MockCell& mock = hardware->mock();
  cellsrv::Cell::Options options;
  options.kind = kind;
  options.data_dir = config.data_dir;
  options.lease.timeout = std::chrono::milliseconds(config.lease_timeout_ms);
  options.allow_detached_operations = config.allow_detached_operations;
  options.scans.pose_timeout = std::chrono::milliseconds(config.scan_pose_timeout_ms);
  options.calibration = config.calibration;
  cellsrv::Cell cell(options, std::move(database), std::move(hardware));
  cellsrv::api::ApiServer server(cell, config.listen_address,
                                 {cellsrv::api::SimServiceFactory(mock)});

  spdlog::info("cell-server {} serving on {} (database {}, schema v{}, cell kind {})",
               cellsrv::Cell::version(), server.address(), cell.database_path(),
               cell.database_schema_version(), cellsrv::CellKindName(kind));
  if (!config.ready_file.empty()) {
    const std::string tmp = config.ready_file + ".tmp";
    std::ofstream(tmp) << server.address() << "\n";
    std::filesystem::rename(tmp, config.ready_file);
  }

  const int signal_number = WaitForStopSignal();
  spdlog::info("received {}; health NOT_SERVING, draining calls for up to {} ms",
               signal_number == SIGTERM ? "SIGTERM" : "SIGINT", config.shutdown_drain_ms);
  server.Shutdown(std::chrono::milliseconds(config.shutdown_drain_ms));
  spdlog::info("cell-server stopped");
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  cellsrv::app::ServerConfig config;
  int exit_code = 0;
  if (!cellsrv::app::ParseConfig(argc, argv, config, exit_code)) return exit_code;
  try {
    return Run(config);
  } catch (const std::exception& e) {
    spdlog::critical("cell-server cannot run: {}", e.what());
    return 1;
  }
}
