# The real services over an in-process gRPC channel against the mock cell and an in-memory
# database.
foreach(name api arbitration robot sensors shutdown)
  cell_add_test(test_server_${name} SOURCES test_server_${name}.cpp
    LIBS cellsrv_mock cellsrv_api_sim cellsrv_storage opencv_imgcodecs PROPERTIES TIMEOUT 300)
  target_include_directories(test_server_${name} PRIVATE "${CMAKE_CURRENT_SOURCE_DIR}/..")
endforeach()
