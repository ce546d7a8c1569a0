dlsm_add_mpi_test(test_parallel SOURCES test_parallel.cpp LIBS dlsm_parallel RANKS 1 2 4 8)
