# The mock cell. Three libraries, dependencies flowing one way:
#   cellsrv_drivers_sim (this folder): the simulated Staubli TX60 with true-vs-nominal
#     kinematics, and the mock cell (deploy/mock-cell.toml) that wires the arm to the scene, the
#     laser scanner and the cameras;
#   cellsrv_sim_scene (scene/): meshes, ray casting, the laser scanner and camera models and
#     their simulated drivers;
#   cellsrv_sim_common (common/): the simulated clock and the seeded random source both use.
add_subdirectory(common)
add_subdirectory(scene)

add_library(cellsrv_drivers_sim STATIC
  src/kinematics.cpp
  src/mock_cell.cpp
  src/sim_robot.cpp
  src/trajectory.cpp)
cell_project_target(cellsrv_drivers_sim)
target_include_directories(cellsrv_drivers_sim
  PUBLIC "$<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>"
  PRIVATE "${CMAKE_CURRENT_SOURCE_DIR}/src")
# mock_cell.h includes the scene's headers; sim_robot.h the robot interface, the clock and Rng.
target_link_libraries(cellsrv_drivers_sim
  PUBLIC cellsrv_drivers cellsrv_sim_common cellsrv_sim_scene Eigen3::Eigen
  PRIVATE fmt::fmt tomlplusplus::tomlplusplus)
