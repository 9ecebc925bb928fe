# The mock cell's scene: meshes, ray casting (Embree 3), the laser profile scanner model, the
# camera renderers and the simulated scanner and camera drivers.
find_package(embree 3 REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs)

add_library(cellsrv_sim_scene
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
target_include_directories(cellsrv_sim_scene
  PUBLIC "$<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>"
  # The header-only parts of the robot side of drivers/sim: Rng (the one seeded generator) and
  # SimDevice (what SimClock steps).
  "$<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/../include>")
target_link_libraries(cellsrv_sim_scene
  PUBLIC cellsrv_drivers Eigen3::Eigen opencv_core
  PRIVATE embree opencv_imgproc)
