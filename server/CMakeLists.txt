# The server: the procedures' algorithms (calibration, vision; no devices), the core (cell), the
# gRPC edge (api, with the mock cell's SimService in cellsrv_api_sim), the mock cell as the
# core's hardware (mock) and the cell-server process (app). Dependencies flow one way:
# app -> {api, mock} -> cell -> {calibration, teaching, localisation, execution, vision}.
add_subdirectory(calibration)
add_subdirectory(teaching)
add_subdirectory(localisation)
add_subdirectory(execution)
add_subdirectory(vision)
add_subdirectory(cell)
add_subdirectory(api)
add_subdirectory(mock)
add_subdirectory(app)
