# The gRPC edge: one handler file per service, the one exception-to-status wrapper, proto
# conversion per domain.
add_library(cellsrv_api STATIC
  src/calibration_service.cpp
  src/convert_calibration.cpp
  src/cell_service.cpp
  src/convert_cell.cpp
  src/convert_geometry.cpp
  src/convert_robot.cpp
  src/convert_sensor.cpp
  src/health_service.cpp
  src/operation_results.cpp
  src/operations_service.cpp
  src/robot_service.cpp
  src/sensor_service.cpp
  src/server.cpp
  src/service_context.cpp
  src/status.cpp
  src/teaching_service.cpp
  src/convert_teaching.cpp
  src/localisation_service.cpp
  src/convert_localisation.cpp
  src/execution_service.cpp
  src/convert_execution.cpp)
cell_project_target(cellsrv_api)
target_include_directories(cellsrv_api PUBLIC
  "$<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>")
target_link_libraries(cellsrv_api PUBLIC cellsrv_cell cell_proto cell_proto_health gRPC::grpc++
  PRIVATE gRPC::grpc++_reflection opencv_imgcodecs spdlog::spdlog fmt::fmt)

# The mock cell's SimService: a target of its own, so that only what serves the mock cell (the
# cell-server process, the tests) links the simulator.
add_library(cellsrv_api_sim STATIC src/sim_service.cpp)
cell_project_target(cellsrv_api_sim)
target_link_libraries(cellsrv_api_sim PUBLIC cellsrv_api cellsrv_drivers_sim
  PRIVATE fmt::fmt)
