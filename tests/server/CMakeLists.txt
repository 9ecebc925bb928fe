# Tests of server/: the procedures' algorithms (calibration/, teaching/, localisation/, vision/),
# the core (cell/), the gRPC services in process against the mock cell (api/) and the process
# configuration (app/).
# mock_cell_fixture.h is shared by api/.
add_subdirectory(calibration)
add_subdirectory(teaching)
add_subdirectory(localisation)
add_subdirectory(execution)
add_subdirectory(vision)
add_subdirectory(cell)
add_subdirectory(api)
add_subdirectory(app)
