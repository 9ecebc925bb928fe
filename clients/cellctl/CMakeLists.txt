# cellctl: the command-line client (main.cpp: the command line; client: one method per command;
# calibrate: the calibration commands and reports; teach: the edge model, teaching and path
# commands, the locate drawings (OpenCV) and the path exports; part: the reference part,
# localisation and path transfer commands; run: the path execution and run commands, the
# tracking-error plot; plot: a line plot drawn with OpenCV into a PNG; output: printing, progress
# and the exit-status contract; scan_writer: StreamScan to CSV / JSON lines).

# The control lease keeper (KeepControl on a thread), shared with the demo client.
add_library(cellctl_lease STATIC lease_keeper.cpp)
cell_project_target(cellctl_lease)
target_include_directories(cellctl_lease PUBLIC "${CMAKE_CURRENT_SOURCE_DIR}")
target_link_libraries(cellctl_lease PUBLIC cell_proto)

add_executable(cellctl main.cpp client.cpp calibrate.cpp teach.cpp part.cpp run.cpp plot.cpp
  output.cpp scan_writer.cpp)
cell_project_target(cellctl)
target_link_libraries(cellctl PRIVATE cellctl_lease cell_proto cell_proto_health CLI11::CLI11
  fmt::fmt opencv_core opencv_imgproc opencv_imgcodecs)
install(TARGETS cellctl RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
