cell_add_test(test_server_config SOURCES test_server_config.cpp LIBS cellsrv_app_config)
target_compile_definitions(test_server_config PRIVATE
  CELL_EXAMPLE_SERVER_TOML="${PROJECT_SOURCE_DIR}/deploy/cell-server.toml")
