#pragma once

// The mock cell: its configuration (deploy/mock-cell.toml) and the object that owns the
// simulated clock and devices. The server creates one MockCell, hands `robot()` to its Cell as a
// Robot, uses `clock()` as the cell clock (StartRealTime(config.real_time_factor) to run it) and
// exposes the simulation-only parts (ground truth, fault injection, clock control) through its
// SimService only.
//
// Configuration file: TOML; see deploy/mock-cell.toml for every key, its unit and default.
// Keys carry their unit in the name (`_mm`, `_deg`, `_s`); angles are degrees in the file and
// radians in the settings structs. Missing keys take the defaults of the settings structs;
// unknown keys inside the tables read here ([cell], [clock], [robot] and its sub-tables) are
// errors, so a typo cannot silently fall back to a default. Other top-level tables (the scene,
// the scanner, ...) are left to their own readers.

#include <cstdint>
#include <filesystem>
#include <memory>
#include <string_view>

#include "cellsrv/drivers/sim/sim_clock.h"
#include "cellsrv/drivers/sim/sim_robot.h"

namespace cellsrv::sim {

struct MockCellConfig {
  /// Seed of the whole cell; each device derives its own streams from it (Rng::DeriveSeed).
  std::uint64_t seed = 1;
  /// Rate at which the server runs simulated time: 1 real time, > 1 faster, infinity as fast as
  /// possible (see SimClock::StartRealTime).
  double real_time_factor = 1.0;
  SimRobotSettings robot;
};

/// Parses the TOML text (`source` names it in error messages). Throws DriverError
/// (kConfiguration) with the key path and the problem for syntax errors, wrong types, unknown
/// keys and invalid values.
MockCellConfig ParseMockCellConfig(std::string_view toml_text,
                                   std::string_view source = "<string>");
/// Reads and parses a file; kConfiguration also when it cannot be read.
MockCellConfig LoadMockCellConfig(const std::filesystem::path& path);

/// Owns the simulated clock (stepped mode until StartRealTime) and the simulated devices.
/// Threading: as SimClock and SimRobot; destroy it only after the server stopped using it.
class MockCell {
 public:
  explicit MockCell(const MockCellConfig& config);
  /// Stops the clock's real-time thread before the devices go away.
  ~MockCell();
  MockCell(const MockCell&) = delete;
  MockCell& operator=(const MockCell&) = delete;

  const MockCellConfig& config() const { return config_; }
  SimClock& clock() { return *clock_; }
  SimRobot& robot() { return *robot_; }

 private:
  MockCellConfig config_;
  std::unique_ptr<SimClock> clock_;
  std::unique_ptr<SimRobot> robot_;
};

}  // namespace cellsrv::sim
