# Daemon tests: the protocol layer (common/protocol*), the daemon's building blocks
# (server/src), and bad input against a real dlsmd on tcp://127.0.0.1:*.
find_package(cppzmq REQUIRED)
set(DLSM_ITEST_DEFS
  DLSM_CLIENT_EXE="$<TARGET_FILE:dlsm>"
  DLSM_DAEMON_EXE="$<TARGET_FILE:dlsmd>"
  DLSM_SOLVER_EXE="$<TARGET_FILE:dlsm-solve>")

dlsm_add_unit_test(test_protocol SOURCES test_protocol.cpp LIBS dlsm_protocol LABELS server)

dlsm_add_unit_test(test_server_store SOURCES test_store.cpp
                   LIBS dlsm_server dlsm_client cppzmq hdf5::hdf5 LABELS server)
target_include_directories(test_server_store PRIVATE ${PROJECT_SOURCE_DIR}/tests/integration)
target_compile_definitions(test_server_store PRIVATE ${DLSM_ITEST_DEFS})
add_dependencies(test_server_store dlsmd)

add_executable(test_bad_input test_bad_input.cpp)
target_link_libraries(test_bad_input PRIVATE dlsm_client cppzmq hdf5::hdf5 dlsm_test_main Catch2::Catch2)
target_include_directories(test_bad_input PRIVATE ${PROJECT_SOURCE_DIR}/tests/integration)
target_compile_definitions(test_bad_input PRIVATE ${DLSM_ITEST_DEFS}
                           DLSM_LIBHDF5_DEFECTS="${PROJECT_SOURCE_DIR}/tests/fuzz/libhdf5-defects")
add_dependencies(test_bad_input dlsm dlsmd dlsm-solve)
add_test(NAME test_bad_input COMMAND test_bad_input)
set_tests_properties(test_bad_input PROPERTIES LABELS "integration;server" PROCESSORS 2 TIMEOUT 300
                     ENVIRONMENT "${DLSM_MPI_TEST_ENV}")

# Limits that protect the daemon (unread replies, jobs per user, descriptors, revoked keys):
# one ctest test per tag, each with its own daemon.
add_executable(test_limits test_limits.cpp)
target_link_libraries(test_limits PRIVATE dlsm_client cppzmq hdf5::hdf5 dlsm_test_main Catch2::Catch2)
target_include_directories(test_limits PRIVATE ${PROJECT_SOURCE_DIR}/tests/integration)
target_compile_definitions(test_limits PRIVATE ${DLSM_ITEST_DEFS})
add_dependencies(test_limits dlsm dlsmd dlsm-solve)
foreach(tag reply-window job-limits fd revoke)
  add_test(NAME limits.${tag} COMMAND test_limits "[${tag}]")
  set_tests_properties(limits.${tag} PROPERTIES
    LABELS "integration;server" PROCESSORS 2 TIMEOUT 120 ENVIRONMENT "${DLSM_MPI_TEST_ENV}")
endforeach()

dlsm_add_unit_test(test_slurm_backend SOURCES test_slurm_backend.cpp LIBS dlsm_server LABELS server)
