# End-to-end test: the real cell-server process with its health and reflection services,
# called by cellctl and by the Python client (issue 2's acceptance test).
include("${PROJECT_SOURCE_DIR}/clients/python/cmake/CellPytest.cmake")
cell_add_pytest(e2e_cell_server "${CMAKE_CURRENT_SOURCE_DIR}/test_cell_server_e2e.py")
set_property(TEST e2e_cell_server APPEND PROPERTY LABELS "e2e")
