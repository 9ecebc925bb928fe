# The calibration algorithms on synthetic data with known ground truth, and their benchmarks.
cell_add_test(test_sphere_fit SOURCES test_sphere_fit.cpp LIBS cellsrv_calibration)
cell_add_test(test_ball_matching SOURCES test_ball_matching.cpp LIBS cellsrv_calibration)
cell_add_test(test_tool_tip SOURCES test_tool_tip.cpp LIBS cellsrv_calibration)
cell_add_benchmark(bench_sphere_fit SOURCES bench_sphere_fit.cpp
  LIBS cellsrv_calibration pcl_segmentation pcl_sample_consensus pcl_common)
