# cell-demo: the scripted sensor demo of `make demo` (clients/demo/demo.sh runs it).
add_executable(cell-demo cell_demo.cpp)
cell_project_target(cell-demo)
target_link_libraries(cell-demo PRIVATE cell_proto cellctl_lease Eigen3::Eigen opencv_core
  opencv_imgproc opencv_imgcodecs)
