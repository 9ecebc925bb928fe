cell_add_test(test_server_operations SOURCES test_server_operations.cpp LIBS cellsrv_cell)
cell_add_test(test_paired_scans SOURCES test_paired_scans.cpp ${PROJECT_SOURCE_DIR}/server/cell/src/paired_scans.cpp LIBS cellsrv_drivers_sim spdlog::spdlog fmt::fmt PROPERTIES TIMEOUT 180)
target_include_directories(test_paired_scans PRIVATE ${PROJECT_SOURCE_DIR}/server/cell/include)
