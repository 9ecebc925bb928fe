# 2D vision on camera images (OpenCV): the tool tip in the tool cameras, the overhead camera's
# model of the table plane. Pure functions, no devices or gRPC.
add_library(cellsrv_vision STATIC
  src/overhead_calibration.cpp
  src/part_silhouette.cpp
  src/tool_tip_detector.cpp)
cell_project_target(cellsrv_vision)
target_include_directories(cellsrv_vision
  PUBLIC "$<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>")
target_link_libraries(cellsrv_vision PUBLIC cellsrv_drivers Eigen3::Eigen opencv_core
  PRIVATE opencv_imgproc opencv_calib3d fmt::fmt JsonCpp::JsonCpp)
