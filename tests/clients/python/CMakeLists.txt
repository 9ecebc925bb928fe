# The Python client against a real cell-server process.
cell_add_pytest(python_cellclient "${CMAKE_CURRENT_SOURCE_DIR}/test_cellclient.py" TIMEOUT 300)
# StreamScan from Python: every profile of a sweep paired with its latched pose, through
# latency spikes, checked against every controller cycle; and the scan operation.
cell_add_pytest(python_paired_scans "${CMAKE_CURRENT_SOURCE_DIR}/test_paired_scans.py" TIMEOUT 300)
# The calibration clients: the Python client's calibrate_*, verify_calibration and calibration
# versions, and cellctl calibrate / calibration, on a mock cell as fast as it runs.
cell_add_pytest(python_calibration "${CMAKE_CURRENT_SOURCE_DIR}/test_calibration.py" TIMEOUT 900)
# The teaching clients: the Python client's edge models, locate_edge, coarse (and fine) teaching
# and path export, and cellctl model / teach / path (the locate PNG, the exports byte for byte),
# on a mock cell 20 times faster than real time.
cell_add_pytest(python_teaching "${CMAKE_CURRENT_SOURCE_DIR}/test_teaching.py" TIMEOUT 600)
# The localisation clients: the Python client's reference parts, localise_part, localisations,
# transfer_path and capture_table_background, and cellctl part (teach-reference, localise, show,
# list, delete, transfer, background), on a mock cell 20 times faster than real time.
cell_add_pytest(python_localisation "${CMAKE_CURRENT_SOURCE_DIR}/test_localisation.py" TIMEOUT 600)
# The execution clients: the Python client's execute_path (waited for, or streamed with
# stream_tracking_error), get_run, list_runs and plot_tracking_error, and cellctl run (execute,
# show --plot, list, watch), on a mock cell 20 times faster than real time (mockcell.py, shared
# with test_localisation.py).
cell_add_pytest(python_execution "${CMAKE_CURRENT_SOURCE_DIR}/test_execution.py" TIMEOUT 600)
