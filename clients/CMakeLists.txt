add_subdirectory(cellctl)
add_subdirectory(python)
