# Edge models on synthetic laser profiles with known ground truth, and the locate benchmark.
cell_add_test(test_edge_model SOURCES test_edge_model.cpp LIBS cellsrv_teaching)
cell_add_test(test_edge_model_store SOURCES test_edge_model_store.cpp LIBS cellsrv_teaching)
cell_add_benchmark(bench_edge_locate SOURCES bench_edge_locate.cpp LIBS cellsrv_teaching)
cell_add_test(test_coarse_path SOURCES test_coarse_path.cpp LIBS cellsrv_teaching)
cell_add_test(test_fine_path SOURCES test_fine_path.cpp LIBS cellsrv_teaching)
