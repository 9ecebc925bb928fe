#pragma once

// cell-server configuration: defaults, then the TOML file (--config), then command-line flags.

#include <string>
#include <vector>

#include "cellsrv/cell/calibration.h"

namespace cellsrv::app {

struct ServerConfig {
  std::string listen_address = "127.0.0.1:50051";  ///< host:port; port 0 picks a free port.
  std::string data_dir = "./var";                  ///< Holds cell.sqlite3 and backups/.
  std::string cell_kind = "mock";                  ///< "mock" or "hardware".
  std::string log_level = "info";                  ///< trace, debug, info, warn, error.
  int shutdown_drain_ms = 5000;                    ///< In-flight calls get this long after SIGTERM.
  std::string ready_file;  ///< If set, the bound address is written here once serving.
  /// Mock cell configuration (TOML, see deploy/mock-cell.toml); empty: the built-in defaults.
  std::string mock_cell_config;
  /// The control lease's deadman: heartbeats must come this often (wall time), 10 to 10000.
  int lease_timeout_ms = 200;
  /// Whether a long operation may be started detached from the control lease.
  bool allow_detached_operations = false;
  /// How long a profile waits for its latched pose (cell time), 100 to 60000.
  int scan_pose_timeout_ms = 5000;
  /// Table [calibration]: where the calibration artefacts are (base frame, mm) and the mounting
  /// drawings the calibrations start from (deploy/cell-server.toml lists every key).
  CalibrationSetup calibration;
};

/// Parses argv. Returns false with `exit_code` set when the process should exit at once
/// (--help, --version, or an error, which is printed to stderr naming the key or flag).
bool ParseConfig(int argc, const char* const* argv, ServerConfig& config, int& exit_code);

/// Reads a TOML configuration file over `config`; throws std::runtime_error naming the file,
/// the key and the problem.
void LoadConfigFile(const std::string& path, ServerConfig& config);

}  // namespace cellsrv::app
