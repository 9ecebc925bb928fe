# storage: the cell's SQLite database (schema migrations, repositories). SQLite and SQLiteCpp
# stay private: no public header includes them.
add_library(cellsrv_storage
  src/audit_log.cpp
  src/calibration_repository.cpp
  src/database.cpp
  src/edge_model_repository.cpp
  src/errors.cpp
  src/localisation_repository.cpp
  src/migrations.cpp
  src/path_repository.cpp
  src/pose_codec.cpp
  src/reference_part_repository.cpp
  src/repository_util.cpp
  src/resources.cpp
  src/run_repository.cpp
  src/table_background_repository.cpp)
cell_project_target(cellsrv_storage)
target_include_directories(cellsrv_storage
  PUBLIC "$<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>"
  PRIVATE "${CMAKE_CURRENT_SOURCE_DIR}/src")
target_link_libraries(cellsrv_storage
  PUBLIC cellsrv_drivers
  PRIVATE SQLiteCpp SQLite::SQLite3 spdlog::spdlog fmt::fmt)

# cellsrv_sqlite: the pose SQL functions as an SQLite loadable extension, so the sqlite3 shell
# can read the path_poses and run_tracking_error views: `.load <build>/storage/cellsrv_sqlite`.
add_library(cellsrv_sqlite MODULE src/pose_codec.cpp)
cell_project_target(cellsrv_sqlite)
set_target_properties(cellsrv_sqlite PROPERTIES PREFIX "" OUTPUT_NAME cellsrv_sqlite)
target_compile_definitions(cellsrv_sqlite PRIVATE CELLSRV_SQLITE_EXTENSION)
target_include_directories(cellsrv_sqlite PRIVATE "${CMAKE_CURRENT_SOURCE_DIR}/src")
target_link_libraries(cellsrv_sqlite PRIVATE cellsrv_drivers)
