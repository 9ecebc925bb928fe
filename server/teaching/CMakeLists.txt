# The teaching algorithms (docs/teaching.md): edge models on laser profiles, pure functions with
# a Settings and a Result struct, no devices, threads, storage or gRPC.
add_library(cellsrv_teaching STATIC
  src/coarse_path.cpp
  src/edge_model.cpp
  src/edge_model_types.cpp
  src/edge_model_store.cpp
  src/fine_path.cpp)
cell_project_target(cellsrv_teaching)
target_include_directories(cellsrv_teaching
  PUBLIC "$<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>")
target_link_libraries(cellsrv_teaching PUBLIC cellsrv_drivers Eigen3::Eigen
  PRIVATE JsonCpp::JsonCpp)
