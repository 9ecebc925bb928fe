add_executable(cellctl main.cpp)
cell_project_target(cellctl)
target_link_libraries(cellctl PRIVATE cell_proto cell_proto_health CLI11::CLI11)
install(TARGETS cellctl RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
