# Loopback integration tests of dlsmd + dlsm + mpirun + dlsm-solve (tests/integration). Each
# test case is its own ctest test (they run in parallel with ctest -j); every one starts its
# own daemon on tcp://127.0.0.1:* in its own temporary state folder.
find_package(cppzmq REQUIRED)

# An integration test program: links what support.hpp needs and knows the three executables.
function(dlsm_add_itest name source)
  add_executable(${name} ${source})
  target_link_libraries(${name} PRIVATE dlsm_client cppzmq hdf5::hdf5 dlsm_test_main Catch2::Catch2)
  target_include_directories(${name} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
  add_dependencies(${name} dlsm dlsmd dlsm-solve)
  target_compile_definitions(${name} PRIVATE
    DLSM_CLIENT_EXE="$<TARGET_FILE:dlsm>"
    DLSM_DAEMON_EXE="$<TARGET_FILE:dlsmd>"
    DLSM_SOLVER_EXE="$<TARGET_FILE:dlsm-solve>")
endfunction()

dlsm_add_itest(test_jobs test_jobs.cpp)
foreach(tag flow fetch-running daemon-restart fetch-resume cancel queue wrong-server-key dead-rank progress-tty)
  add_test(NAME integration.${tag} COMMAND test_jobs "[${tag}]")
  set_tests_properties(integration.${tag} PROPERTIES
    LABELS "integration" PROCESSORS 2 TIMEOUT 300 ENVIRONMENT "${DLSM_MPI_TEST_ENV}")
endforeach()

# Random and damaged frames against a live dlsmd over CURVE (test_frames.cpp): the daemon
# stays up and serves a normal client afterwards. A few thousand messages, bounded to seconds.
dlsm_add_itest(test_frames test_frames.cpp)
add_test(NAME integration.frames COMMAND test_frames "[frames]")
set_tests_properties(integration.frames PROPERTIES
  LABELS "integration" PROCESSORS 2 TIMEOUT 120 ENVIRONMENT "${DLSM_MPI_TEST_ENV}")
