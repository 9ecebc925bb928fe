#include <cmath>

#include <spdlog/spdlog.h>

#include "cellsrv/drivers/sim/mock_cell.h"
#include "server/cell/hardware.h"

namespace cellsrv {
namespace {

class MockHardware final : public CellHardware {
 public:
  explicit MockHardware(const sim::MockCellConfig& config)
      : mock_(std::make_unique<sim::MockCell>(config)) {}
  ~MockHardware() override { Stop(); }

  Robot& robot() override { return mock_->robot(); }
  Clock& clock() override { return mock_->clock(); }
  std::vector<const Driver*> drivers() const override { return {&mock_->robot()}; }
  sim::MockCell* mock_cell() override { return mock_.get(); }

  void Start() override {
    auto& robot = mock_->robot();
    robot.Configure();
    robot.Activate();
    const double factor = mock_->config().real_time_factor;
    mock_->clock().StartRealTime(factor);
    spdlog::info("mock cell: seed {}, clock at {} x real time, robot {} ({}) {}",
                 mock_->config().seed,
                 std::isinf(factor) ? "free-running" : fmt::format("{}", factor), robot.id(),
                 robot.model(), LifecycleName(robot.state()));
  }

  void Stop() override {
    auto& robot = mock_->robot();
    robot.Stop();
    if (robot.state() == Lifecycle::kActive) {
      try {
        robot.Deactivate();
      } catch (const std::exception& e) {
        spdlog::warn("mock cell: deactivating the robot: {}", e.what());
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
