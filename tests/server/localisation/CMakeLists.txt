# Registration on synthetic key areas with a known pose; organised scans and their stored form;
# the registration benchmark on scans of the mock cell (against PCL and Open3D).
cell_add_test(test_icp SOURCES test_icp.cpp LIBS cellsrv_localisation)
cell_add_test(test_scan_cloud SOURCES test_scan_cloud.cpp LIBS cellsrv_localisation)
cell_add_benchmark(bench_icp SOURCES bench_icp.cpp
  LIBS cellsrv_localisation cellsrv_sim_scene pcl_registration pcl_search pcl_kdtree pcl_common
  Open3D::Open3D)
# GCC 12 sees an out-of-bounds SSE load in PCL's float Umeyama (Eigen, inlined into this file):
# a known false positive of -Warray-bounds in Eigen's packet loads, not in our code.
set_source_files_properties(bench_icp.cpp PROPERTIES COMPILE_OPTIONS -Wno-array-bounds)
# Key areas and part frames; the default key areas registered on the mock cell's scene and laser
# model over random tilted placements.
cell_add_test(test_key_areas SOURCES test_key_areas.cpp
  LIBS cellsrv_localisation cellsrv_sim_scene PROPERTIES TIMEOUT 600)
