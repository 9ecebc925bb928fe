# The sensor demo end to end: a real cell-server, the cell-demo client, checks of its pictures.
cell_add_test(test_demo SOURCES test_demo.cpp
  LIBS cell_proto cellsrv_drivers_sim opencv_imgproc opencv_imgcodecs
  PROPERTIES TIMEOUT 300)
add_dependencies(test_demo cell-server cell-demo)
target_compile_definitions(test_demo PRIVATE
  CELL_SERVER_EXE="$<TARGET_FILE:cell-server>"
  CELL_DEMO_EXE="$<TARGET_FILE:cell-demo>"
  CELL_MOCK_CELL_TOML="${PROJECT_SOURCE_DIR}/deploy/mock-cell.toml")
