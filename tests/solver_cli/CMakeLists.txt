find_program(DLSM_H5DIFF h5diff REQUIRED)
add_executable(test_solve_cli test_solve_cli.cpp)
target_link_libraries(test_solve_cli PRIVATE dlsm_results dlsm_test_main Catch2::Catch2)
add_dependencies(test_solve_cli dlsm-solve dlsm dlsmd)
target_compile_definitions(test_solve_cli PRIVATE
  DLSM_SOLVE_EXE="$<TARGET_FILE:dlsm-solve>"
  DLSM_CLI_EXE="$<TARGET_FILE:dlsm>"
  DLSM_DLSMD_EXE="$<TARGET_FILE:dlsmd>"
  DLSM_MPIRUN="${MPIEXEC_EXECUTABLE}"
  DLSM_H5DIFF="${DLSM_H5DIFF}"
  DLSM_EXAMPLES="${PROJECT_SOURCE_DIR}/examples")
add_test(NAME test_solve_cli COMMAND test_solve_cli)
set_tests_properties(test_solve_cli PROPERTIES LABELS "integration" PROCESSORS 2)

# A full disk (a tmpfs the test mounts: it runs as root, as in CI) under the results folder.
add_executable(test_disk_full test_disk_full.cpp)
target_link_libraries(test_disk_full PRIVATE dlsm_results dlsm_test_main Catch2::Catch2)
add_dependencies(test_disk_full dlsm-solve dlsm)
target_compile_definitions(test_disk_full PRIVATE
  DLSM_SOLVE_EXE="$<TARGET_FILE:dlsm-solve>"
  DLSM_CLI_EXE="$<TARGET_FILE:dlsm>"
  DLSM_MPIRUN="${MPIEXEC_EXECUTABLE}")
add_test(NAME test_disk_full COMMAND test_disk_full)
set_tests_properties(test_disk_full PROPERTIES LABELS "integration" PROCESSORS 2 TIMEOUT 600)
