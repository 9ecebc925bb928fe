# The mock cell (drivers/sim) as the Cell's hardware. Kept out of the core: only the cell-server
# process and the tests link it. (Its simulation API, the SimService, is in server/api as
# cellsrv_api_sim, with the other gRPC handlers.)
add_library(cellsrv_mock STATIC src/mock_hardware.cpp)
cell_project_target(cellsrv_mock)
target_include_directories(cellsrv_mock PUBLIC
  "$<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>")
target_link_libraries(cellsrv_mock PUBLIC cellsrv_cell cellsrv_drivers_sim
  PRIVATE spdlog::spdlog fmt::fmt)
