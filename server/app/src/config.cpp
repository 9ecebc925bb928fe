#include "cellsrv/app/config.h"

#include <cmath>
#include <iostream>
#include <limits>
#include <stdexcept>
#include <utility>

#include <fmt/format.h>
#include <toml++/toml.h>
#include <CLI/CLI.hpp>

#include "cellsrv/cell/cell.h"

namespace cellsrv::app {

namespace {

template <typename T>
void Read(const toml::table& table, const std::string& path, const char* key, T& out) {
  const toml::node* node = table.get(key);
  if (node == nullptr) return;
  if constexpr (std::is_same_v<T, int>) {
    const auto v = node->value<int64_t>();
    if (!v || *v < std::numeric_limits<int>::min() || *v > std::numeric_limits<int>::max()) {
      throw std::runtime_error(fmt::format("{}: '{}' must be an integer", path, key));
    }
    out = static_cast<int>(*v);
  } else if constexpr (std::is_same_v<T, bool>) {
    const auto v = node->value_exact<bool>();
    if (!v) throw std::runtime_error(fmt::format("{}: '{}' must be true or false", path, key));
    out = *v;
  } else {
    const auto v = node->value<std::string>();
    if (!v) throw std::runtime_error(fmt::format("{}: '{}' must be a string", path, key));
    out = *v;
  }
}

Eigen::Vector3d ReadVector(const toml::table& table, const std::string& path,
                           const std::string& key, const Eigen::Vector3d& fallback) {
  const toml::node* node = table.get(key);
  if (node == nullptr) return fallback;
  const toml::array* array = node->as_array();
  Eigen::Vector3d v;
  if (array == nullptr || array->size() != 3) {
    throw std::runtime_error(fmt::format("{}: '{}' must be an array of 3 numbers", path, key));
  }
  for (int i = 0; i < 3; ++i) {
    const auto x = (*array)[static_cast<std::size_t>(i)].value<double>();
    if (!x || !std::isfinite(*x)) {
      throw std::runtime_error(
          fmt::format("{}: '{}' must be an array of 3 finite numbers", path, key));
    }
    v(i) = *x;
  }
  return v;
}

void RequireKnown(const toml::table& table, const std::string& path,
                  std::initializer_list<const char*> known) {
  for (const auto& [key, value] : table) {
    bool ok = false;
    for (const char* k : known) ok = ok || key.str() == k;
    if (!ok) throw std::runtime_error(fmt::format("{}: unknown key '{}'", path, key.str()));
  }
}

// A drawing: position_mm and rpy_deg (roll, pitch, yaw about the flange's x, y, z).
Pose ReadDrawing(const toml::table& table, const std::string& path, const Pose& fallback) {
  RequireKnown(table, path, {"position_mm", "rpy_deg"});
  const Eigen::Vector3d position = ReadVector(table, path, "position_mm", fallback.position_mm);
  if (table.get("rpy_deg") == nullptr) return Pose{position, fallback.orientation};
  const Eigen::Vector3d rpy = ReadVector(table, path, "rpy_deg", Eigen::Vector3d::Zero());
  const Eigen::Quaterniond q = Eigen::AngleAxisd(DegToRad(rpy(2)), Eigen::Vector3d::UnitZ()) *
                               Eigen::AngleAxisd(DegToRad(rpy(1)), Eigen::Vector3d::UnitY()) *
                               Eigen::AngleAxisd(DegToRad(rpy(0)), Eigen::Vector3d::UnitX());
  return Pose{position, q.normalized()};
}

void ReadCalibration(const toml::table& table, const std::string& path, CalibrationSetup& setup) {
  RequireKnown(
      table, path,
      {"ball_center_mm", "ball_diameter_mm", "tool_station_mm", "table_height_mm", "tool_camera_a",
       "tool_camera_b", "overhead_camera", "overhead_park_mm", "laser_drawing", "tool_drawing"});
  setup.ball_center_mm = ReadVector(table, path, "ball_center_mm", setup.ball_center_mm);
  setup.tool_station_mm = ReadVector(table, path, "tool_station_mm", setup.tool_station_mm);
  setup.overhead_park_mm = ReadVector(table, path, "overhead_park_mm", setup.overhead_park_mm);
  for (const auto& [key, out] : {std::pair{"ball_diameter_mm", &setup.ball_diameter_mm},
                                 std::pair{"table_height_mm", &setup.table_height_mm}}) {
    if (const toml::node* node = table.get(key)) {
      const auto v = node->value<double>();
      if (!v || !std::isfinite(*v)) {
        throw std::runtime_error(fmt::format("{}.{}: must be a finite number", path, key));
      }
      *out = *v;
    }
  }
  if (!(setup.ball_diameter_mm >= 5.0 && setup.ball_diameter_mm <= 100.0)) {
    throw std::runtime_error(
        fmt::format("{}.ball_diameter_mm: must be 5 to 100, got {}", path, setup.ball_diameter_mm));
  }
  Read(table, path, "tool_camera_a", setup.tool_camera_a);
  Read(table, path, "tool_camera_b", setup.tool_camera_b);
  Read(table, path, "overhead_camera", setup.overhead_camera);
  for (const auto& [key, out] : {std::pair{"laser_drawing", &setup.laser_drawing},
                                 std::pair{"tool_drawing", &setup.tool_drawing}}) {
    if (const toml::node* node = table.get(key)) {
      const toml::table* sub = node->as_table();
      if (sub == nullptr) {
        throw std::runtime_error(fmt::format("{}.{}: must be a table", path, key));
      }
      *out = ReadDrawing(*sub, path + "." + key, *out);
    }
  }
}

void CheckRanges(const std::string& source, const ServerConfig& config) {
  if (config.lease_timeout_ms < 10 || config.lease_timeout_ms > 10000) {
    throw std::runtime_error(fmt::format("{}: 'lease_timeout_ms' must be 10 to 10000, got {}",
                                         source, config.lease_timeout_ms));
  }
  if (config.scan_pose_timeout_ms < 100 || config.scan_pose_timeout_ms > 60000) {
    throw std::runtime_error(fmt::format("{}: 'scan_pose_timeout_ms' must be 100 to 60000, got {}",
                                         source, config.scan_pose_timeout_ms));
  }
}

}  // namespace

void LoadConfigFile(const std::string& path, ServerConfig& config) {
  toml::table table;
  try {
    table = toml::parse_file(path);
  } catch (const toml::parse_error& e) {
    throw std::runtime_error(fmt::format("{}:{}:{}: {}", path, e.source().begin.line,
                                         e.source().begin.column, e.description()));
  }
  static const char* kKnown[] = {"listen_address",
                                 "data_dir",
                                 "cell_kind",
                                 "log_level",
                                 "shutdown_drain_ms",
                                 "ready_file",
                                 "mock_cell_config",
                                 "lease_timeout_ms",
                                 "allow_detached_operations",
                                 "scan_pose_timeout_ms",
                                 "calibration"};
  for (const auto& [key, value] : table) {
    bool known = false;
    for (const char* k : kKnown) known = known || key.str() == k;
    if (!known) throw std::runtime_error(fmt::format("{}: unknown key '{}'", path, key.str()));
  }
  Read(table, path, "listen_address", config.listen_address);
  Read(table, path, "data_dir", config.data_dir);
  Read(table, path, "cell_kind", config.cell_kind);
  Read(table, path, "log_level", config.log_level);
  Read(table, path, "shutdown_drain_ms", config.shutdown_drain_ms);
  Read(table, path, "ready_file", config.ready_file);
  Read(table, path, "mock_cell_config", config.mock_cell_config);
  Read(table, path, "lease_timeout_ms", config.lease_timeout_ms);
  Read(table, path, "allow_detached_operations", config.allow_detached_operations);
  Read(table, path, "scan_pose_timeout_ms", config.scan_pose_timeout_ms);
  if (const toml::node* node = table.get("calibration")) {
    const toml::table* calibration = node->as_table();
    if (calibration == nullptr) {
      throw std::runtime_error(fmt::format("{}: 'calibration' must be a table", path));
    }
    ReadCalibration(*calibration, path + ": calibration", config.calibration);
  }
  CheckRanges(path, config);
}

bool ParseConfig(int argc, const char* const* argv, ServerConfig& config, int& exit_code) {
  CLI::App cli{"cell-server: the robot cell server (gRPC)"};
  cli.set_version_flag("--version", std::string(cellsrv::Cell::version()));
  std::string config_file;
  ServerConfig flags;
  cli.add_option("-c,--config", config_file, "TOML configuration file")->check(CLI::ExistingFile);
  auto* listen = cli.add_option("--listen", flags.listen_address,
                                "listen address host:port (default 127.0.0.1:50051)");
  auto* data = cli.add_option("--data-dir", flags.data_dir, "data directory (default ./var)");
  auto* kind = cli.add_option("--cell-kind", flags.cell_kind, "mock or hardware (default mock)")
                   ->check(CLI::IsMember({"mock", "hardware"}));
  auto* level =
      cli.add_option("--log-level", flags.log_level, "trace|debug|info|warn|error (default info)")
          ->check(CLI::IsMember({"trace", "debug", "info", "warn", "error"}));
  auto* drain = cli.add_option("--shutdown-drain-ms", flags.shutdown_drain_ms,
                               "time in-flight calls get after SIGTERM (default 5000)")
                    ->check(CLI::Range(0, 60000));
  auto* ready = cli.add_option("--ready-file", flags.ready_file,
                               "write the bound address to this file once serving");
  auto* mock = cli.add_option("--mock-cell-config", flags.mock_cell_config,
                              "mock cell TOML (default: built-in defaults)")
                   ->check(CLI::ExistingFile);
  auto* lease = cli.add_option("--lease-timeout-ms", flags.lease_timeout_ms,
                               "control lease deadman timeout (default 200)")
                    ->check(CLI::Range(10, 10000));
  auto* detach = cli.add_flag("--allow-detached-operations", flags.allow_detached_operations,
                              "let long operations run detached from the control lease");
  auto* pose_timeout = cli.add_option("--scan-pose-timeout-ms", flags.scan_pose_timeout_ms,
                                      "how long a profile waits for its latched pose "
                                      "(default 5000)")
                           ->check(CLI::Range(100, 60000));
  try {
    cli.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    exit_code = cli.exit(e);
    return false;
  }
  try {
    if (!config_file.empty()) LoadConfigFile(config_file, config);
  } catch (const std::exception& e) {
    std::cerr << "cell-server: " << e.what() << "\n";
    exit_code = 2;
    return false;
  }
  if (*listen) config.listen_address = flags.listen_address;
  if (*data) config.data_dir = flags.data_dir;
  if (*kind) config.cell_kind = flags.cell_kind;
  if (*level) config.log_level = flags.log_level;
  if (*drain) config.shutdown_drain_ms = flags.shutdown_drain_ms;
  if (*ready) config.ready_file = flags.ready_file;
  if (*mock) config.mock_cell_config = flags.mock_cell_config;
  if (*lease) config.lease_timeout_ms = flags.lease_timeout_ms;
  if (*detach) config.allow_detached_operations = flags.allow_detached_operations;
  if (*pose_timeout) config.scan_pose_timeout_ms = flags.scan_pose_timeout_ms;
  return true;
}

}  // namespace cellsrv::app
