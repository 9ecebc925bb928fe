cell_add_test(test_server_operations SOURCES test_server_operations.cpp LIBS cellsrv_cell)
cell_add_test(test_server_api SOURCES test_server_api.cpp LIBS cellsrv_api cellsrv_storage)
cell_add_test(test_server_config SOURCES test_server_config.cpp LIBS cellsrv_app_config)
cell_add_test(test_server_robot SOURCES test_server_robot.cpp LIBS cellsrv_api cellsrv_storage
  PROPERTIES TIMEOUT 180)
target_compile_definitions(test_server_config PRIVATE
  CELL_EXAMPLE_SERVER_TOML="${PROJECT_SOURCE_DIR}/deploy/cell-server.toml")
find_package(OpenCV REQUIRED COMPONENTS core imgcodecs)
cell_add_test(test_server_sensors SOURCES test_server_sensors.cpp
  LIBS cellsrv_api cellsrv_storage opencv_imgcodecs PROPERTIES TIMEOUT 300)
