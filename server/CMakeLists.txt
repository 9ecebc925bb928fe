# The server: the core (cell), the gRPC edge (api), the mock cell as the core's hardware (mock)
# and the cell-server process (app). Dependencies flow one way: app -> mock -> api -> cell.
add_subdirectory(cell)
add_subdirectory(api)
add_subdirectory(mock)
add_subdirectory(app)
