#pragma once

// The hardware a Cell owns: the drivers and the cell clock. The mock cell is one implementation
// (server/mock, MockHardware); a cell with real devices is another.

#include <memory>
#include <string>
#include <vector>

#include "cellsrv/drivers/camera.h"
#include "cellsrv/drivers/clock.h"
#include "cellsrv/drivers/profile_scanner.h"
#include "cellsrv/drivers/robot.h"

namespace cellsrv {

class CellHardware {
 public:
  virtual ~CellHardware() = default;

  virtual Robot& robot() = 0;
  /// The laser profile scanner on the flange.
  virtual ProfileScanner& scanner() = 0;
  /// A camera by its driver id. Throws Error kNotFound (reason CAMERA_NOT_FOUND, field
  /// `camera_id`) naming the id and the known ids when there is no such camera.
  virtual Camera& camera(const std::string& id) = 0;
  /// The camera ids, in configuration order.
  virtual std::vector<std::string> camera_ids() const = 0;
  virtual Clock& clock() = 0;
  /// Every driver (robot, scanner, cameras), for the cell's info and state.
  virtual std::vector<const Driver*> drivers() const = 0;
  /// Brings the drivers to ACTIVE and starts the clock. Throws DriverError when a device cannot.
  virtual void Start() = 0;
  /// Stops any motion and deactivates the drivers; idempotent, never throws.
  virtual void Stop() = 0;
};

}  // namespace cellsrv
