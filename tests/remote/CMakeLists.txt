# Remote and secure access (issue 6): a real OpenSSH sshd per test on a loopback port (generated
# host and user keys), dlsmd with CURVE, the real client. Each test case is its own ctest test.
find_package(cppzmq REQUIRED)
add_executable(test_remote test_remote.cpp)
target_link_libraries(test_remote PRIVATE dlsm_client cppzmq hdf5::hdf5 dlsm_test_main Catch2::Catch2)
target_include_directories(test_remote PRIVATE ${CMAKE_CURRENT_SOURCE_DIR} ${PROJECT_SOURCE_DIR}/tests/integration)
add_dependencies(test_remote dlsm dlsmd dlsm-solve)
target_compile_definitions(test_remote PRIVATE
  DLSM_CLIENT_EXE="$<TARGET_FILE:dlsm>"
  DLSM_DAEMON_EXE="$<TARGET_FILE:dlsmd>"
  DLSM_SOLVER_EXE="$<TARGET_FILE:dlsm-solve>")
foreach(tag ssh-flow ssh-hostkey ssh-auth ssh-passphrase ssh-config ssh-jump ssh-password ssh-kbdint ssh-connect ssh-reconnect ssh-watch-drop odd-keys curve isolation ssh-server-start)
  add_test(NAME remote.${tag} COMMAND test_remote "[${tag}]")
  set_tests_properties(remote.${tag} PROPERTIES
    LABELS "remote" PROCESSORS 2 TIMEOUT 120 ENVIRONMENT "${DLSM_MPI_TEST_ENV}")
endforeach()
