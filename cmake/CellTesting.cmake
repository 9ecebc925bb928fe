include(GoogleTest)

# cell_add_test(<name> SOURCES <src>... [LIBS <lib>...] [PROPERTIES <prop> <value>...]):
# one GoogleTest executable per test file, each test case discovered by CTest as
# "<name>.<Suite>.<Case>", so that `ctest -R <name>` selects one file's tests.
function(cell_add_test name)
  cmake_parse_arguments(arg "" "" "SOURCES;LIBS;PROPERTIES" ${ARGN})
  add_executable(${name} ${arg_SOURCES})
  cell_project_target(${name})
  target_link_libraries(${name} PRIVATE ${arg_LIBS} GTest::gtest GTest::gmock GTest::gtest_main)
  gtest_discover_tests(${name}
    WORKING_DIRECTORY "${CMAKE_BINARY_DIR}"
    DISCOVERY_TIMEOUT 60
    TEST_PREFIX "${name}."
    PROPERTIES ${arg_PROPERTIES})
endfunction()

# cell_add_benchmark(<name> SOURCES <src>... [LIBS <lib>...]): a Google Benchmark executable
# named bench_*; `make bench` runs every one of them with JSON output into out/bench/.
function(cell_add_benchmark name)
  cmake_parse_arguments(arg "" "" "SOURCES;LIBS" ${ARGN})
  if(NOT CELL_BUILD_BENCHMARKS)
    return()
  endif()
  add_executable(${name} ${arg_SOURCES})
  cell_project_target(${name})
  target_link_libraries(${name} PRIVATE ${arg_LIBS} benchmark::benchmark)
  set_property(GLOBAL APPEND PROPERTY CELL_BENCHMARKS ${name})
endfunction()

include(CellPytest)
