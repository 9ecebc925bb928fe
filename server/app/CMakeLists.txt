# Configuration of the cell-server process (TOML file + flags), and the process itself.
add_library(cellsrv_app_config STATIC src/config.cpp)
cell_project_target(cellsrv_app_config)
target_include_directories(cellsrv_app_config PUBLIC
  "$<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>")
target_link_libraries(cellsrv_app_config PUBLIC cellsrv_cell PRIVATE CLI11::CLI11
  tomlplusplus::tomlplusplus)

add_executable(cell-server src/main.cpp)
cell_project_target(cell-server)
target_link_libraries(cell-server PRIVATE cellsrv_mock cellsrv_api_sim cellsrv_app_config
  spdlog::spdlog)
install(TARGETS cell-server RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
