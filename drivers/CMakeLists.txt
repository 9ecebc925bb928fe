# Hardware vocabulary and driver interfaces (robot, clock, lifecycle, errors); plain C++ and
# Eigen, no gRPC. drivers/sim is the mock cell.
add_library(cellsrv_drivers STATIC
  src/driver.cpp
  src/steady_clock.cpp)
cell_project_target(cellsrv_drivers)
target_include_directories(cellsrv_drivers PUBLIC
  "$<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>")
target_link_libraries(cellsrv_drivers PUBLIC Eigen3::Eigen opencv_core)

add_subdirectory(sim)
