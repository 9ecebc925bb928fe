# The vision code on images the mock cell's cameras render, against their projected truth.
cell_add_test(test_tool_tip_detector SOURCES test_tool_tip_detector.cpp
  LIBS cellsrv_vision cellsrv_drivers_sim opencv_imgproc PROPERTIES TIMEOUT 300)
cell_add_test(test_overhead_calibration SOURCES test_overhead_calibration.cpp
  LIBS cellsrv_vision cellsrv_drivers_sim opencv_imgproc PROPERTIES TIMEOUT 300)
cell_add_test(test_part_silhouette SOURCES test_part_silhouette.cpp
  LIBS cellsrv_vision opencv_imgproc)
