# Python client (cellclient): pure Python over the modules that proto/ generates into
# ${CELL_PYTHON_DIR}. Nothing to compile; see clients/python/README.md.

# Checks at build time that the package imports against the generated modules
# (-B: no bytecode in the source tree).
add_custom_target(cell_python_client ALL
  COMMAND ${CMAKE_COMMAND} -E env
          "PYTHONPATH=${CELL_PYTHON_DIR}:${CMAKE_CURRENT_SOURCE_DIR}"
          ${CELL_PYTHON} -B -c "import cellclient, cellclient.testing"
  COMMENT "Checking that the Python client imports"
  VERBATIM)
add_dependencies(cell_python_client cell_proto_python)
