# Finds the Debian packages that deploy/install-deps.sh installs. One place for all of them.
find_package(Threads REQUIRED)
find_package(Protobuf REQUIRED)
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(spdlog REQUIRED)
find_package(fmt REQUIRED)
find_package(SQLite3 REQUIRED)
find_package(SQLiteCpp REQUIRED)
find_package(CLI11 REQUIRED)
find_package(tomlplusplus REQUIRED)
find_package(jsoncpp 1.9 CONFIG REQUIRED)
find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc imgcodecs calib3d)
# The mock cell's ray casting (drivers/sim/scene).
find_package(embree 3 REQUIRED)

find_package(gRPC 1.51 CONFIG REQUIRED)
find_program(GRPC_CPP_PLUGIN grpc_cpp_plugin REQUIRED)
find_program(GRPC_PYTHON_PLUGIN grpc_python_plugin REQUIRED)
# The Python client and tests use Debian's python3-grpcio and python3-protobuf, so they run under
# Debian's interpreter even where another python3 comes first in PATH (pyenv, venvs).
find_program(CELL_PYTHON python3 PATHS /usr/bin NO_DEFAULT_PATH)
if(NOT CELL_PYTHON)
  find_program(CELL_PYTHON python3 REQUIRED)
endif()

# Standard gRPC protos (health, reflection) from Debian's grpc-proto package.
find_path(GRPC_PROTO_DIR grpc/health/v1/health.proto PATHS /usr/share/grpc-proto REQUIRED)

if(CELL_BUILD_TESTS)
  find_package(GTest REQUIRED)
endif()
if(CELL_BUILD_BENCHMARKS)
  find_package(benchmark REQUIRED)
  # PCL and Open3D are only the peers the benchmarks measure ours against (bench_sphere_fit,
  # bench_icp). PCL's segmentation needs features, which would look for VTK (whose CMake config
  # wants MPI and Qt); the benchmarks use no VTK code, so VTK is not looked for.
  set(CMAKE_DISABLE_FIND_PACKAGE_VTK TRUE)
  find_package(PCL 1.13 REQUIRED COMPONENTS common sample_consensus segmentation registration)
  unset(CMAKE_DISABLE_FIND_PACKAGE_VTK)
  # Open3D's version file accepts only its exact version; Debian 12 has 0.16.1.
  find_package(Open3D REQUIRED)
  if(Open3D_VERSION VERSION_LESS 0.16 OR NOT Open3D_VERSION VERSION_LESS 0.17)
    message(FATAL_ERROR "bench_icp measures against Open3D 0.16, found ${Open3D_VERSION}")
  endif()
endif()
