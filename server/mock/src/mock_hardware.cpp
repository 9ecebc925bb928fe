#include <cmath>

#include <fmt/format.h>
#include <fmt/ranges.h>
#include <spdlog/spdlog.h>

#include "cellsrv/cell/errors.h"
#include "cellsrv/mock/mock_hardware.h"

namespace cellsrv {

MockHardware::MockHardware(const sim::MockCellConfig& config)
    : mock_(std::make_unique<sim::MockCell>(config)) {}

MockHardware::~MockHardware() { Stop(); }

Robot& MockHardware::robot() { return mock_->robot(); }

ProfileScanner& MockHardware::scanner() { return mock_->scanner(); }

Camera& MockHardware::camera(const std::string& id) {
  for (sim::SimCamera* c : mock_->cameras()) {
    if (c->id() == id) return *c;
  }
  throw Error(ErrorCode::kNotFound, "CAMERA_NOT_FOUND",
              fmt::format("there is no camera '{}'; the cameras are: {}", id,
                          fmt::join(camera_ids(), ", ")),
              "camera_id");
}
std::vector<std::string> MockHardware::camera_ids() const {
  std::vector<std::string> ids;
  for (sim::SimCamera* c : mock_->cameras()) ids.push_back(c->id());
  return ids;
}
Clock& MockHardware::clock() { return mock_->clock(); }

std::vector<const Driver*> MockHardware::drivers() const {
  std::vector<const Driver*> out{&mock_->robot(), &mock_->scanner()};
  for (sim::SimCamera* c : mock_->cameras()) out.push_back(c);
  return out;
}
void MockHardware::Start() {
  auto& robot = mock_->robot();
  robot.Configure();
  robot.Activate();
  auto& scanner = mock_->scanner();
  scanner.Configure();
  scanner.Activate();
  for (sim::SimCamera* c : mock_->cameras()) {
    c->Configure();
    c->Activate();
  }
  const double factor = mock_->config().real_time_factor;
  mock_->clock().StartRealTime(factor);
  spdlog::info(
      "mock cell: seed {}, clock at {} x real time, robot {} ({}) {}, scanner {} {}, "
      "cameras {}",
      mock_->config().seed, std::isinf(factor) ? "free-running" : fmt::format("{}", factor),
      robot.id(), robot.model(), LifecycleName(robot.state()), scanner.id(),
      LifecycleName(scanner.state()), fmt::join(camera_ids(), ", "));
}

void MockHardware::Stop() {
  auto& robot = mock_->robot();
  robot.Stop();
  auto& scanner = mock_->scanner();
  try {
    scanner.StopFreeRunning();
  } catch (const std::exception& e) {
    spdlog::warn("mock cell: stopping the scanner: {}", e.what());
  }
  std::vector<Driver*> devices{&robot, &scanner};
  for (sim::SimCamera* c : mock_->cameras()) devices.push_back(c);
  for (Driver* d : devices) {
    if (d->state() != Lifecycle::kActive) continue;
    try {
      d->Deactivate();
    } catch (const std::exception& e) {
      spdlog::warn("mock cell: deactivating {}: {}", d->id(), e.what());
    }
  }
  mock_->clock().StopRealTime();
}

}  // namespace cellsrv
