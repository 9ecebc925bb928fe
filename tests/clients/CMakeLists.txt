# Tests of the clients: the Python client (pytest against a real server) and the demo.
add_subdirectory(python)
add_subdirectory(demo)
