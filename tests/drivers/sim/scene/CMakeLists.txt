# Tests of the mock cell's scene, laser scanner and cameras (drivers/sim/scene), and of the whole
# mock cell built from deploy/mock-cell.toml (test_mock_cell_*). Each file is its own executable.
# The test_sim_scene_* tests link cellsrv_sim_scene alone: the scene must not need the arm.
set(mock_cell_toml "${PROJECT_SOURCE_DIR}/deploy/mock-cell.toml")

foreach(name sim_scene_mesh sim_scene_scanner sim_scene_camera sim_scene_drivers)
  cell_add_test(test_${name}
    SOURCES test_${name}.cpp
    LIBS cellsrv_sim_scene
    PROPERTIES LABELS sim_scene)
endforeach()

foreach(name mock_cell_config mock_cell_scanning mock_cell_determinism)
  cell_add_test(test_${name}
    SOURCES test_${name}.cpp
    LIBS cellsrv_drivers_sim opencv_imgproc
    PROPERTIES TIMEOUT 120 LABELS sim_scene)
  target_compile_definitions(test_${name} PRIVATE CELL_MOCK_CELL_TOML="${mock_cell_toml}")
endforeach()

cell_add_benchmark(bench_sim_scanner SOURCES bench_sim_scanner.cpp LIBS cellsrv_sim_scene)
