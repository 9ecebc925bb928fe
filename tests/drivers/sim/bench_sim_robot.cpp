// How much faster than real time the mock arm simulates: a blended continuous path with the
// state read every 4 ms cycle (as a 250 Hz state stream does), on one thread. The counter
// sim_s_per_wall_s is simulated seconds per wall second; the issue asks for >= 50.

#include <vector>

#include <benchmark/benchmark.h>

#include "cellsrv/drivers/sim/mock_cell.h"
#include "cellsrv/drivers/units.h"

namespace cellsrv::sim {
namespace {

Pose PointingDown(double x, double y, double z) {
  Pose pose;
  pose.position_mm = Eigen::Vector3d(x, y, z);
  pose.orientation = Eigen::AngleAxisd(kPi, Eigen::Vector3d::UnitY());
  return pose;
}

// A closed loop of 8 via points, blended with 10 mm radius at 100 mm/s (about 9 s).
const std::vector<Pose>& Loop() {
  static const std::vector<Pose> loop{
      PointingDown(500.0, -100.0, 300.0), PointingDown(550.0, -50.0, 280.0),
      PointingDown(550.0, 50.0, 260.0),   PointingDown(500.0, 100.0, 280.0),
      PointingDown(400.0, 100.0, 300.0),  PointingDown(350.0, 50.0, 320.0),
      PointingDown(350.0, -50.0, 300.0),  PointingDown(400.0, -100.0, 300.0)};
  return loop;
}

void RunLoops(benchmark::State& bench, bool with_truth) {
  MockCell cell(LoadMockCellConfig(CELL_MOCK_CELL_TOML));
  SimRobot& robot = cell.robot();
  robot.Configure();
  robot.Activate();
  robot.MoveLinear(PointingDown(400.0, -100.0, 300.0), CartesianMotion{});
  robot.WaitMotionDone(std::chrono::seconds(10));
  PathMotion motion;
  motion.blended = true;
  motion.blend_radius_mm = 10.0;
  motion.motion.speed_mm_per_s = 100.0;
  std::int64_t cycles = 0;
  double checksum = 0.0;
  for (auto _ : bench) {
    robot.MovePath(Loop(), motion);
    while (true) {
      cell.clock().StepCycles(1);
      ++cycles;
      const RobotState state = robot.ReadState();
      checksum += state.tcp_speed_mm_per_s;
      if (with_truth) checksum += robot.Truth().T_base_tool().position_mm.x();
      if (state.mode == RobotMode::kIdle) break;
    }
  }
  benchmark::DoNotOptimize(checksum);
  const double sim_s = static_cast<double>(cycles) * ToSeconds(SimClock::kCycle);
  bench.counters["sim_s"] = sim_s;
  bench.counters["sim_s_per_wall_s"] = benchmark::Counter(sim_s, benchmark::Counter::kIsRate);
}

void BM_ContinuousPathWithStateEveryCycle(benchmark::State& bench) { RunLoops(bench, false); }
void BM_ContinuousPathWithStateAndGroundTruthEveryCycle(benchmark::State& bench) {
  RunLoops(bench, true);
}

BENCHMARK(BM_ContinuousPathWithStateEveryCycle)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_ContinuousPathWithStateAndGroundTruthEveryCycle)
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

}  // namespace
}  // namespace cellsrv::sim

BENCHMARK_MAIN();
