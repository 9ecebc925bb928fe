# The localisation algorithms (docs/localisation.md): registration of laser scans of a part's key
# areas to the reference part's, pure functions with a Settings and a Result struct, no devices,
# threads, storage or gRPC.
add_library(cellsrv_localisation STATIC
  src/fit_quality.cpp
  src/icp.cpp
  src/key_areas.cpp
  src/scan_cloud.cpp)
cell_project_target(cellsrv_localisation)
target_include_directories(cellsrv_localisation
  PUBLIC "$<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>")
target_link_libraries(cellsrv_localisation PUBLIC Eigen3::Eigen cellsrv_drivers PRIVATE fmt::fmt JsonCpp::JsonCpp)
