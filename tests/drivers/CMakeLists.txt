# Tests and benchmark of drivers/ and the mock cell's simulated arm (drivers/sim). Each test file
# is its own GoogleTest executable; all use the mock cell's ground truth (SimRobot::Truth()).
set(mock_cell_toml "${CMAKE_CURRENT_SOURCE_DIR}/../../deploy/mock-cell.toml")

foreach(name sim_kinematics sim_accuracy sim_motion sim_latch sim_determinism sim_config
        sim_clock sim_rng)
  cell_add_test(test_${name}
    SOURCES test_${name}.cpp
    LIBS cellsrv_drivers_sim
    PROPERTIES TIMEOUT 120 LABELS drivers)
  target_compile_definitions(test_${name} PRIVATE CELL_MOCK_CELL_TOML="${mock_cell_toml}")
endforeach()

cell_add_benchmark(bench_sim_robot
  SOURCES bench_sim_robot.cpp
  LIBS cellsrv_drivers_sim)
if(TARGET bench_sim_robot)
  target_compile_definitions(bench_sim_robot PRIVATE CELL_MOCK_CELL_TOML="${mock_cell_toml}")
endif()
