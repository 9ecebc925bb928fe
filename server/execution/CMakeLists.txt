# The execution algorithms (docs/execution.md): the tool's targets along a path and the tracking
# error against the feature the laser measures, pure functions and a meter, no devices,
# threads, storage or gRPC.
add_library(cellsrv_execution STATIC
  src/tool_path.cpp
  src/tracking_error.cpp)
cell_project_target(cellsrv_execution)
target_include_directories(cellsrv_execution
  PUBLIC "$<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>")
target_link_libraries(cellsrv_execution PUBLIC Eigen3::Eigen PRIVATE cellsrv_teaching fmt::fmt)
