# The server core (no gRPC, no simulator): the Cell, operations, arbitration, the lease and the
# paired scans. Hardware reaches it through the CellHardware interface.
configure_file(src/version.h.in "${CMAKE_CURRENT_BINARY_DIR}/generated/cellsrv/cell/version.h"
  @ONLY)
add_library(cellsrv_cell STATIC
  src/calibration.cpp
  src/calibration_laser.cpp
  src/calibration_overhead.cpp
  src/calibration_tool.cpp
  src/cell.cpp
  src/errors.cpp
  src/execution.cpp
  src/lease.cpp
  src/localisation.cpp
  src/localisation_overhead.cpp
  src/motion.cpp
  src/operations.cpp
  src/paired_scans.cpp
  src/teaching.cpp
  src/teaching_coarse.cpp
  src/teaching_fine.cpp
  src/teaching_manual.cpp)
cell_project_target(cellsrv_cell)
target_include_directories(cellsrv_cell
  PUBLIC "$<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>"
  PRIVATE "${CMAKE_CURRENT_BINARY_DIR}/generated")
target_link_libraries(cellsrv_cell PUBLIC cellsrv_storage cellsrv_drivers cellsrv_calibration
  cellsrv_teaching cellsrv_vision cellsrv_localisation cellsrv_execution Threads::Threads
  PRIVATE opencv_imgcodecs spdlog::spdlog fmt::fmt)
