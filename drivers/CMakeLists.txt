# Hardware vocabulary and driver interfaces (header-only so far); drivers/sim is the mock cell.
add_library(cellsrv_drivers INTERFACE)
target_include_directories(cellsrv_drivers INTERFACE
  "$<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>")
target_link_libraries(cellsrv_drivers INTERFACE Eigen3::Eigen)
