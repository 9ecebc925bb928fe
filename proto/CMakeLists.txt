# The one proto library: C++ messages and gRPC stubs for the server and cellctl, and Python
# modules (messages + stubs) for the Python client, generated at build time with protoc.

set(CELL_PROTOS
  cell/v1/geometry.proto
  cell/v1/operation.proto
  cell/v1/operations_service.proto
  cell/v1/cell_service.proto
  cell/v1/robot_service.proto
  cell/v1/sensor_service.proto
  cell/v1/calibration_service.proto
  cell/v1/localisation_service.proto
  cell/v1/execution_service.proto
  cell/v1/teaching_service.proto
  cell/v1/sim_service.proto
  google/rpc/status.proto
  google/rpc/error_details.proto)
# Files that define services and so get gRPC stubs (the others hold messages only).
set(CELL_GRPC_PROTOS
  cell/v1/operations_service.proto
  cell/v1/cell_service.proto
  cell/v1/robot_service.proto
  cell/v1/sensor_service.proto
  cell/v1/calibration_service.proto
  cell/v1/localisation_service.proto
  cell/v1/execution_service.proto
  cell/v1/teaching_service.proto
  cell/v1/sim_service.proto)
# Standard gRPC protos (Debian's grpc-proto): health (served by us) and reflection (for clients).
set(GRPC_STD_PROTOS
  grpc/health/v1/health.proto
  grpc/reflection/v1alpha/reflection.proto)

set(gen_cpp "${CMAKE_CURRENT_BINARY_DIR}/cpp")
set(gen_py "${CELL_PYTHON_DIR}")
file(MAKE_DIRECTORY "${gen_cpp}" "${gen_py}")

# cell_generate(<root> <proto> <grpc> <lang>...): runs protoc on <root>/<proto> for the
# languages named (cpp, python), with gRPC stubs when <grpc> is TRUE. Appends the outputs to
# cpp_srcs and py_srcs in the caller's scope.
function(cell_generate root proto with_grpc)
  get_filename_component(dir "${proto}" DIRECTORY)
  get_filename_component(stem "${proto}" NAME_WE)
  set(outs)
  set(args)
  if("cpp" IN_LIST ARGN)
    list(APPEND outs "${gen_cpp}/${dir}/${stem}.pb.cc" "${gen_cpp}/${dir}/${stem}.pb.h")
    list(APPEND args "--cpp_out=${gen_cpp}")
    if(with_grpc)
      list(APPEND outs "${gen_cpp}/${dir}/${stem}.grpc.pb.cc" "${gen_cpp}/${dir}/${stem}.grpc.pb.h")
      list(APPEND args "--plugin=protoc-gen-grpc=${GRPC_CPP_PLUGIN}" "--grpc_out=${gen_cpp}")
    endif()
  endif()
  if("python" IN_LIST ARGN)
    list(APPEND outs "${gen_py}/${dir}/${stem}_pb2.py")
    list(APPEND args "--python_out=${gen_py}")
    if(with_grpc)
      list(APPEND outs "${gen_py}/${dir}/${stem}_pb2_grpc.py")
      list(APPEND args "--plugin=protoc-gen-grpcpy=${GRPC_PYTHON_PLUGIN}" "--grpcpy_out=${gen_py}")
    endif()
  endif()
  add_custom_command(
    OUTPUT ${outs}
    COMMAND protobuf::protoc "-I${root}" "-I${Protobuf_INCLUDE_DIR}" ${args} "${root}/${proto}"
    DEPENDS "${root}/${proto}" protobuf::protoc
    COMMENT "protoc ${proto}"
    VERBATIM)
  foreach(o IN LISTS outs)
    if(o MATCHES "\\.py$")
      list(APPEND py_srcs "${o}")
    else()
      list(APPEND cpp_srcs "${o}")
    endif()
  endforeach()
  set(cpp_srcs ${cpp_srcs} PARENT_SCOPE)
  set(py_srcs ${py_srcs} PARENT_SCOPE)
endfunction()

set(cpp_srcs)
set(py_srcs)
foreach(p IN LISTS CELL_PROTOS)
  set(with_grpc FALSE)
  if(p IN_LIST CELL_GRPC_PROTOS)
    set(with_grpc TRUE)
  endif()
  cell_generate("${CMAKE_CURRENT_SOURCE_DIR}" "${p}" ${with_grpc} cpp python)
endforeach()

add_library(cell_proto STATIC ${cpp_srcs})
target_include_directories(cell_proto SYSTEM PUBLIC "${gen_cpp}")
target_link_libraries(cell_proto PUBLIC protobuf::libprotobuf gRPC::grpc++)

# grpc.health.v1 in C++: the server implements it (server/api/health_service.h) and cellctl calls
# it. Reflection needs no C++ code of ours: the server's plug-in (grpc++_reflection) brings its
# own, and only the Python tests call it.
set(cpp_srcs)
cell_generate("${GRPC_PROTO_DIR}" grpc/health/v1/health.proto TRUE cpp)
add_library(cell_proto_health STATIC ${cpp_srcs})
target_include_directories(cell_proto_health SYSTEM PUBLIC "${gen_cpp}")
target_link_libraries(cell_proto_health PUBLIC protobuf::libprotobuf gRPC::grpc++)

foreach(p IN LISTS GRPC_STD_PROTOS)
  # Python's `grpc` is grpcio itself, so the Python modules of these protos live under
  # `grpc_std` (same proto packages and method paths, another Python module path).
  string(REGEX REPLACE "^grpc/" "grpc_std/" py_proto "${p}")
  configure_file("${GRPC_PROTO_DIR}/${p}" "${CMAKE_CURRENT_BINARY_DIR}/std/${py_proto}" COPYONLY)
  cell_generate("${CMAKE_CURRENT_BINARY_DIR}/std" "${py_proto}" TRUE python)
endforeach()

add_custom_target(cell_proto_python ALL DEPENDS ${py_srcs})
