# Tests and benchmark of storage/. Each test file is its own GoogleTest executable.
set(storage_test_tmp "${CMAKE_CURRENT_BINARY_DIR}/tmp")

foreach(name database repositories paths crash)
  cell_add_test(test_storage_${name}
    SOURCES test_storage_${name}.cpp
    LIBS cellsrv_storage fmt::fmt
    PROPERTIES TIMEOUT 120)
  # Scratch files go to the build tree on the real disk, never to a tmpfs.
  target_compile_definitions(test_storage_${name} PRIVATE
    CELL_STORAGE_TEST_TMP_DIR="${storage_test_tmp}")
endforeach()

# The migration tests drive the internal migration runner directly.
target_include_directories(test_storage_database PRIVATE "${PROJECT_SOURCE_DIR}/storage/src")
target_link_libraries(test_storage_database PRIVATE SQLiteCpp)

cell_add_benchmark(bench_storage
  SOURCES bench_storage.cpp
  LIBS cellsrv_storage SQLiteCpp fmt::fmt)
if(TARGET bench_storage)
  target_compile_definitions(bench_storage PRIVATE
    CELL_STORAGE_TEST_TMP_DIR="${storage_test_tmp}")
endif()
