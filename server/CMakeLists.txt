# The server core (no gRPC): the Cell, operations, procedures.
configure_file(cell/version.h.in "${CMAKE_CURRENT_BINARY_DIR}/generated/server/cell/version.h" @ONLY)
add_library(cellsrv_cell STATIC cell/cell.cpp cell/mock_hardware.cpp cell/motion.cpp
  cell/operations.cpp)
cell_project_target(cellsrv_cell)
target_include_directories(cellsrv_cell PUBLIC
  "${PROJECT_SOURCE_DIR}" "${CMAKE_CURRENT_BINARY_DIR}/generated")
target_link_libraries(cellsrv_cell PUBLIC cellsrv_storage cellsrv_drivers cellsrv_drivers_sim
  spdlog::spdlog fmt::fmt
  Threads::Threads)

# The gRPC edge: services, status mapping, proto conversion.
find_package(OpenCV REQUIRED COMPONENTS core imgcodecs)
add_library(cellsrv_api STATIC api/convert.cpp api/health_service.cpp api/server.cpp
  api/services.cpp api/status.cpp)
cell_project_target(cellsrv_api)
target_link_libraries(cellsrv_api PUBLIC cellsrv_cell cell_proto cell_proto_health gRPC::grpc++
  PRIVATE gRPC::grpc++_reflection opencv_imgcodecs)

# Configuration of the cell-server process (TOML file + flags).
add_library(cellsrv_app_config STATIC app/config.cpp)
cell_project_target(cellsrv_app_config)
target_link_libraries(cellsrv_app_config PUBLIC cellsrv_cell PRIVATE CLI11::CLI11
  tomlplusplus::tomlplusplus)

add_executable(cell-server app/main.cpp)
cell_project_target(cell-server)
target_link_libraries(cell-server PRIVATE cellsrv_api cellsrv_app_config)
install(TARGETS cell-server RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
