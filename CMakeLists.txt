cmake_minimum_required(VERSION 3.25)

project(cell_server
  VERSION 0.1.0
  DESCRIPTION "Robot cell server: laser-taught path following"
  LANGUAGES C CXX)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE RelWithDebInfo CACHE STRING "Build type" FORCE)
endif()

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)

list(APPEND CMAKE_MODULE_PATH "${CMAKE_CURRENT_SOURCE_DIR}/cmake")
option(CELL_BUILD_TESTS "Build tests" ON)
option(CELL_BUILD_BENCHMARKS "Build benchmarks" ON)

include(GNUInstallDirs)
include(CellWarnings)
include(CellDependencies)
include(CellTesting)
if(CELL_BUILD_TESTS)
  enable_testing()
endif()

# Where scripts and tests find the Python client's generated stubs and the binaries.
set(CELL_PYTHON_DIR "${CMAKE_BINARY_DIR}/python")

add_subdirectory(proto)
add_subdirectory(drivers)
add_subdirectory(storage)
add_subdirectory(server)
add_subdirectory(clients)
add_subdirectory(deploy)

if(CELL_BUILD_TESTS)
  add_subdirectory(tests)
endif()
