# The real services over an in-process gRPC channel against the mock cell and an in-memory
# database.
foreach(name api arbitration robot sensors shutdown)
  cell_add_test(test_server_${name} SOURCES test_server_${name}.cpp
    LIBS cellsrv_mock cellsrv_api_sim cellsrv_storage opencv_imgcodecs PROPERTIES TIMEOUT 300)
  target_include_directories(test_server_${name} PRIVATE "${CMAKE_CURRENT_SOURCE_DIR}/..")
endforeach()

# The calibrations against the mock cell's ground truth: long procedures (many sweeps and servo
# poses), run with the simulated clock at ten times real time.
cell_add_test(test_server_calibration SOURCES test_server_calibration.cpp
  LIBS cellsrv_mock cellsrv_api_sim cellsrv_storage PROPERTIES TIMEOUT 1800)
target_include_directories(test_server_calibration PRIVATE "${CMAKE_CURRENT_SOURCE_DIR}/..")

# Teaching against the mock cell's true feature curve: a laser calibration, a coarse teach and
# fine passes, with the simulated clock at ten times real time.
cell_add_test(test_server_teaching SOURCES test_server_teaching.cpp
  LIBS cellsrv_mock cellsrv_api_sim cellsrv_storage PROPERTIES TIMEOUT 1200)
target_include_directories(test_server_teaching PRIVATE "${CMAKE_CURRENT_SOURCE_DIR}/..")

# Localisation against the mock cell's true part placements: a laser calibration, a coarse teach,
# a reference part and 50 localisations each with the arm's errors off and on, with the simulated
# clock at ten times real time.
cell_add_test(test_server_localisation SOURCES test_server_localisation.cpp
  LIBS cellsrv_mock cellsrv_api_sim cellsrv_storage PROPERTIES TIMEOUT 1800)
target_include_directories(test_server_localisation PRIVATE "${CMAKE_CURRENT_SOURCE_DIR}/..")

# Execution against the mock cell's truth: the calibrations, a coarse and a fine teach, the fine
# path executed and the CAD baselines, with the simulated clock at ten times real time.
cell_add_test(test_server_execution SOURCES test_server_execution.cpp
  LIBS cellsrv_mock cellsrv_api_sim cellsrv_storage PROPERTIES TIMEOUT 1800)
target_include_directories(test_server_execution PRIVATE "${CMAKE_CURRENT_SOURCE_DIR}/..")
