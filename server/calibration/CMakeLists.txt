# The calibration algorithms (docs/architecture.md, "Calibration"): pure functions with a
# Settings and a Result struct, no devices, threads, storage or gRPC. The device choreography
# that feeds them (sweeps, servoing, saving) lives in server/cell.
add_library(cellsrv_calibration STATIC
  src/ball_matching.cpp
  src/sphere_fit.cpp
  src/tool_tip.cpp)
cell_project_target(cellsrv_calibration)
target_include_directories(cellsrv_calibration
  PUBLIC "$<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>")
target_link_libraries(cellsrv_calibration PUBLIC cellsrv_drivers Eigen3::Eigen)
