# Tests and benchmark of the mock cell's simulated arm (drivers/sim) and of what it shares with
# the scene (drivers/sim/common). Each test file is its own GoogleTest executable; all use the
# mock cell's ground truth (SimRobot::Truth()).
set(mock_cell_toml "${PROJECT_SOURCE_DIR}/deploy/mock-cell.toml")

foreach(name sim_kinematics sim_accuracy sim_motion sim_latch sim_determinism sim_config
        sim_clock)
  cell_add_test(test_${name}
    SOURCES test_${name}.cpp
    LIBS cellsrv_drivers_sim
    PROPERTIES TIMEOUT 120 LABELS drivers)
  target_compile_definitions(test_${name} PRIVATE CELL_MOCK_CELL_TOML="${mock_cell_toml}")
endforeach()
# The seeded random source alone: it must build with cellsrv_sim_common only.
cell_add_test(test_sim_rng
  SOURCES test_sim_rng.cpp
  LIBS cellsrv_sim_common
  PROPERTIES TIMEOUT 120 LABELS drivers)

cell_add_benchmark(bench_sim_robot
  SOURCES bench_sim_robot.cpp
  LIBS cellsrv_drivers_sim)
if(TARGET bench_sim_robot)
  target_compile_definitions(bench_sim_robot PRIVATE CELL_MOCK_CELL_TOML="${mock_cell_toml}")
endif()
add_subdirectory(scene)
