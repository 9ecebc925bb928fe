# The tool's targets and the tracking error on synthetic paths and features with known errors.
cell_add_test(test_tracking_error SOURCES test_tracking_error.cpp LIBS cellsrv_execution cellsrv_teaching)
