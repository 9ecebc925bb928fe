# The mock cell's simulated devices: a Staubli TX60 with true-vs-nominal kinematics, the
# simulated clock, and the mock cell (deploy/mock-cell.toml) that wires the arm to the scene,
# the laser scanner and the cameras of scene/.
add_library(cellsrv_drivers_sim STATIC
  src/kinematics.cpp
  src/mock_cell.cpp
  src/sim_clock.cpp
  src/sim_robot.cpp
  src/trajectory.cpp)
cell_project_target(cellsrv_drivers_sim)
target_include_directories(cellsrv_drivers_sim
  PUBLIC "$<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>"
  PRIVATE "${CMAKE_CURRENT_SOURCE_DIR}/src")
target_link_libraries(cellsrv_drivers_sim
  PUBLIC cellsrv_drivers cellsrv_sim_scene Threads::Threads
  PRIVATE fmt::fmt tomlplusplus::tomlplusplus)
add_subdirectory(scene)
