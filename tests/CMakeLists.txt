# One folder per component under test; each folder owns its CMakeLists.
add_subdirectory(drivers)
add_subdirectory(sim_scene)
add_subdirectory(storage)
add_subdirectory(server)
add_subdirectory(e2e)
add_subdirectory(lint)
add_subdirectory(demo)
