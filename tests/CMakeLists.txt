# The tests mirror the source folders (drivers/, storage/, server/, clients/); each folder owns
# its CMakeLists. e2e/ starts the real cell-server process; lint/ keeps the tree clean.
add_subdirectory(drivers)
add_subdirectory(storage)
add_subdirectory(server)
add_subdirectory(clients)
add_subdirectory(e2e)
add_subdirectory(lint)
