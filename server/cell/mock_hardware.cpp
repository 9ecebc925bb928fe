#include <cmath>

#include <fmt/format.h>
#include <fmt/ranges.h>
#include <spdlog/spdlog.h>

#include "cellsrv/drivers/sim/mock_cell.h"
#include "server/cell/errors.h"
#include "server/cell/hardware.h"

namespace cellsrv {
namespace {

class MockHardware final : public CellHardware {
 public:
  explicit MockHardware(const sim::MockCellConfig& config)
      : mock_(std::make_unique<sim::MockCell>(config)) {}
  ~MockHardware() override { Stop(); }

  Robot& robot() override { return mock_->robot(); }
  ProfileScanner& scanner() override { return mock_->scanner(); }
  Camera& camera(const std::string& id) override {
    for (sim::SimCamera* c : mock_->cameras()) {
      if (c->id() == id) return *c;
    }
    throw Error(ErrorCode::kNotFound, "CAMERA_NOT_FOUND",
                fmt::format("there is no camera '{}'; the cameras are: {}", id,
                            fmt::join(camera_ids(), ", ")),
                "camera_id");
  }
  std::vector<std::string> camera_ids() const override {
    std::vector<std::string> ids;
    for (sim::SimCamera* c : mock_->cameras()) ids.push_back(c->id());
    return ids;
  }
  Clock& clock() override { return mock_->clock(); }
  std::vector<const Driver*> drivers() const override {
    std::vector<const Driver*> out{&mock_->robot(), &mock_->scanner()};
    for (sim::SimCamera* c : mock_->cameras()) out.push_back(c);
    return out;
  }
  sim::MockCell* mock_cell() override { return mock_.get(); }

  void Start() override {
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

  void Stop() override {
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

 private:
  std::unique_ptr<sim::MockCell> mock_;
};

}  // namespace

std::unique_ptr<CellHardware> MakeMockHardware(const sim::MockCellConfig& config) {
  return std::make_unique<MockHardware>(config);
}

}  // namespace cellsrv
