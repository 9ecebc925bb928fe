# Tests of drivers/: the hardware vocabulary and interfaces (here), the mock cell's simulated arm
# (sim/) and its scene, sensors and the whole mock cell (sim/scene/).
#
# test_drivers_headers links cellsrv_drivers alone, so it fails to build if a public header of
# drivers/include needs something the target does not carry (OpenCV for camera.h).
cell_add_test(test_drivers_headers
  SOURCES test_drivers_headers.cpp
  LIBS cellsrv_drivers
  PROPERTIES LABELS drivers)
add_subdirectory(sim)
