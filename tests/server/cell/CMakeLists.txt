# The server core without gRPC: operations, and the paired scans against the mock cell.
cell_add_test(test_server_operations SOURCES test_server_operations.cpp LIBS cellsrv_cell)
cell_add_test(test_paired_scans SOURCES test_paired_scans.cpp
  LIBS cellsrv_cell cellsrv_drivers_sim spdlog::spdlog fmt::fmt PROPERTIES TIMEOUT 180)
