add_subdirectory(cellctl)
add_subdirectory(demo)
add_subdirectory(python)
