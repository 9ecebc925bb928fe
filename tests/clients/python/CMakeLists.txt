# The Python client against a real cell-server process.
cell_add_pytest(python_cellclient "${CMAKE_CURRENT_SOURCE_DIR}/test_cellclient.py" TIMEOUT 300)
# StreamScan from Python: every profile of a sweep paired with its latched pose, through
# latency spikes, checked against every controller cycle; and the scan operation.
cell_add_pytest(python_paired_scans "${CMAKE_CURRENT_SOURCE_DIR}/test_paired_scans.py" TIMEOUT 300)
