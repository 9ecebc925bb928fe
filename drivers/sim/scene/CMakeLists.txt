# The mock cell's scene: meshes, ray casting (Embree 3), the laser profile scanner model, the
# camera renderers and the simulated scanner and camera drivers. Builds on the simulated clock
# and the seeded random source of common/, never on the arm (drivers/sim).
add_library(cellsrv_sim_scene STATIC
  src/camera_model.cpp
  src/feature_edges.cpp
  src/laser_scanner_model.cpp
  src/mesh_io.cpp
  src/placement.cpp
  src/procedural_part.cpp
  src/scene.cpp
  src/sim_camera.cpp
  src/sim_profile_scanner.cpp)
cell_project_target(cellsrv_sim_scene)
target_include_directories(cellsrv_sim_scene PUBLIC
  "$<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>")
# The public headers use the driver interfaces (camera.h, profile_scanner.h), SimDevice, Eigen
# and cv::Mat; Embree and imgproc stay inside the sources.
target_link_libraries(cellsrv_sim_scene
  PUBLIC cellsrv_drivers cellsrv_sim_common Eigen3::Eigen opencv_core
  PRIVATE embree opencv_imgproc)
