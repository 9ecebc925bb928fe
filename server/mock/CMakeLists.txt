# The mock cell (drivers/sim) as the Cell's hardware, and its simulation API (SimService). Kept
# out of the core: only the cell-server process and the tests link it.
add_library(cellsrv_mock STATIC src/mock_hardware.cpp src/sim_service.cpp)
cell_project_target(cellsrv_mock)
target_include_directories(cellsrv_mock PUBLIC
  "$<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>")
target_link_libraries(cellsrv_mock PUBLIC cellsrv_api cellsrv_drivers_sim
  PRIVATE spdlog::spdlog fmt::fmt)
