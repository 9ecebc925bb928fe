# Registration on synthetic key areas with a known pose.
cell_add_test(test_icp SOURCES test_icp.cpp LIBS cellsrv_localisation)
