#pragma once

// The mock cell (drivers/sim) as a Cell's hardware. The core sees only CellHardware; the
// cell-server process and the tests keep the MockHardware to reach the simulation behind it
// (ground truth, faults, clock control) for the SimService.

#include <memory>

#include "cellsrv/cell/hardware.h"
#include "cellsrv/drivers/sim/mock_cell.h"

namespace cellsrv {

class MockHardware final : public CellHardware {
 public:
  /// Builds the mock cell; throws DriverError(kConfiguration) for an invalid configuration.
  explicit MockHardware(const sim::MockCellConfig& config);
  ~MockHardware() override;

  Robot& robot() override;
  ProfileScanner& scanner() override;
  Camera& camera(const std::string& id) override;
  std::vector<std::string> camera_ids() const override;
  Clock& clock() override;
  std::vector<const Driver*> drivers() const override;
  /// Activates the drivers and starts the clock at the configuration's real-time factor.
  void Start() override;
  void Stop() override;

  /// The simulation behind the hardware; lives as long as this object.
  sim::MockCell& mock() { return *mock_; }

 private:
  std::unique_ptr<sim::MockCell> mock_;
};

}  // namespace cellsrv
