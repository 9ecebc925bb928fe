# What every part of the mock cell shares: the simulated clock that steps the devices (SimClock,
# SimDevice) and the one seeded random source (Rng, DeriveSeed). It depends on drivers/ only, so
# that the scene (drivers/sim/scene) and the arm (drivers/sim) both build on it without
# depending on each other: cellsrv_drivers_sim -> cellsrv_sim_scene -> cellsrv_sim_common ->
# cellsrv_drivers.
add_library(cellsrv_sim_common STATIC
  src/sim_clock.cpp)
cell_project_target(cellsrv_sim_common)
target_include_directories(cellsrv_sim_common PUBLIC
  "$<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>")
# sim_clock.h: cellsrv/drivers/clock.h and std::thread; rng.h: cellsrv/drivers/units.h.
target_link_libraries(cellsrv_sim_common PUBLIC cellsrv_drivers Threads::Threads)
