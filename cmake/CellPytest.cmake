# cell_add_pytest(<name> <test file>... [TIMEOUT <s>] [WORKING_DIRECTORY <dir>] [ROOTDIR <dir>]):
# registers a pytest run of the files as one CTest test, under ${CELL_PYTHON} (Debian's python3
# with grpcio, protobuf and pytest). WORKING_DIRECTORY defaults to the current binary directory,
# ROOTDIR (pytest's rootdir) to the current source directory, TIMEOUT to 120 s.
#
# The test finds the generated modules and the cellclient package through PYTHONPATH and the
# binaries under test through CELL_SERVER and CELLCTL. It writes nothing into the source tree
# (no pytest cache, no bytecode): its temporary files go to <working directory>/<name>.tmp.
# pytest exits non-zero (status 5) when it collects no test, so an empty run fails.
function(cell_add_pytest name)
  cmake_parse_arguments(arg "" "TIMEOUT;WORKING_DIRECTORY;ROOTDIR" "" ${ARGN})
  if(NOT arg_TIMEOUT)
    set(arg_TIMEOUT 120)
  endif()
  if(NOT arg_WORKING_DIRECTORY)
    set(arg_WORKING_DIRECTORY "${CMAKE_CURRENT_BINARY_DIR}")
  endif()
  if(NOT arg_ROOTDIR)
    set(arg_ROOTDIR "${CMAKE_CURRENT_SOURCE_DIR}")
  endif()
  if(NOT arg_UNPARSED_ARGUMENTS)
    message(FATAL_ERROR "cell_add_pytest(${name}): no test file given")
  endif()
  add_test(NAME ${name}
    COMMAND ${CELL_PYTHON} -m pytest -q -p no:cacheprovider
            "--basetemp=${arg_WORKING_DIRECTORY}/${name}.tmp"
            "--rootdir=${arg_ROOTDIR}"
            ${arg_UNPARSED_ARGUMENTS}
    WORKING_DIRECTORY "${arg_WORKING_DIRECTORY}")
  set_tests_properties(${name} PROPERTIES
    TIMEOUT ${arg_TIMEOUT}
    LABELS "python"
    ENVIRONMENT "PYTHONPATH=${CELL_PYTHON_DIR}:${PROJECT_SOURCE_DIR}/clients/python;CELL_SERVER=$<TARGET_FILE:cell-server>;CELLCTL=$<TARGET_FILE:cellctl>;PYTHONDONTWRITEBYTECODE=1")
endfunction()
