# End-to-end tests: the real cell-server process with its health and reflection services, called
# by cellctl and by the Python client; the control lease's deadman with killed clients.
cell_add_pytest(e2e_cell_server "${CMAKE_CURRENT_SOURCE_DIR}/test_cell_server_e2e.py")
set_property(TEST e2e_cell_server APPEND PROPERTY LABELS "e2e")

cell_add_test(test_deadman SOURCES test_deadman.cpp LIBS cell_proto
  PROPERTIES TIMEOUT 900 LABELS e2e)
add_dependencies(test_deadman cell-server cellctl)
target_compile_definitions(test_deadman PRIVATE
  CELL_SERVER_EXE="$<TARGET_FILE:cell-server>"
  CELLCTL_EXE="$<TARGET_FILE:cellctl>")
