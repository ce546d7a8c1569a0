# The Slurm backend's benchmarks (bench/slurm/run.sh, bench/README.md): never part of the
# default build or the test run (EXCLUDE_FROM_ALL; run.sh builds them by name).
add_executable(dlsm-slurm-poll-bench EXCLUDE_FROM_ALL poll_bench.cpp)
target_link_libraries(dlsm-slurm-poll-bench PRIVATE dlsm_server)
# The latency bench starts the tests' throw-away Slurm cluster (tests/support/slurm_cluster.hpp).
if(TARGET dlsm_test_slurm)
  add_executable(dlsm-slurm-sbatch-latency EXCLUDE_FROM_ALL sbatch_latency.cpp)
  target_include_directories(dlsm-slurm-sbatch-latency PRIVATE ${PROJECT_SOURCE_DIR}/tests/support)
  target_link_libraries(dlsm-slurm-sbatch-latency PRIVATE dlsm_server dlsm_test_slurm)
endif()
