# Tests against a real, throw-away Slurm cluster on this machine (issue 22): the fixture
# tests/support/slurm_cluster.hpp (library dlsm_test_slurm) starts munged, slurmctld and two
# slurmd (nodes n1, n2) as root under a temporary folder, on ports chosen at run time. This
# folder holds the fixture's own smoke tests (test_slurm_fixture.cpp) and, with the same helper
# below, the Slurm backend's tests. Label "slurm"; every test case is its own ctest test with its
# own cluster, so ctest -j runs them side by side. Needs the packages slurm-wlm and munge
# (scripts/install-deps.sh test): without them the tests are still added, and fail saying so.

find_program(DLSM_SLURMCTLD_PROGRAM slurmctld PATHS /usr/sbin /sbin)
find_program(DLSM_MUNGED_PROGRAM munged PATHS /usr/sbin /sbin)
if(NOT DLSM_SLURMCTLD_PROGRAM OR NOT DLSM_MUNGED_PROGRAM)
  message(WARNING "slurmctld or munged not found: the slurm tests will fail until you "
                  "install slurm-wlm munge: scripts/install-deps.sh test")
endif()

# One line per rank: rank, size, $SLURM_NODEID, $SLURMD_NODENAME (mpi_probe.cpp).
add_executable(dlsm_mpi_probe mpi_probe.cpp)
target_link_libraries(dlsm_mpi_probe PRIVATE MPI::MPI_CXX)

# dlsm_add_slurm_test(<target> <source> PREFIX <p> TAGS <tag...> [TIMEOUT <s>] [LIBS <libs...>])
#   A Catch2 program linked with the fixture; each tag "[tag]" becomes the ctest test
#   slurm.<p>.<tag>. It knows DLSM_MPI_PROBE_EXE (the probe's path). PROCESSORS 1: the daemons
#   mostly wait, so two clusters fit the 2-core test machine side by side.
function(dlsm_add_slurm_test target source)
  cmake_parse_arguments(T "" "PREFIX;TIMEOUT;PROCESSORS" "TAGS;LIBS" ${ARGN})
  if(NOT T_TIMEOUT)
    set(T_TIMEOUT 120)
  endif()
  if(NOT T_PROCESSORS)
    set(T_PROCESSORS 1)
  endif()
  add_executable(${target} ${source})
  target_link_libraries(${target} PRIVATE dlsm_test_slurm ${T_LIBS} dlsm_test_main
                                          Catch2::Catch2)
  add_dependencies(${target} dlsm_mpi_probe)
  target_compile_definitions(${target} PRIVATE
    DLSM_MPI_PROBE_EXE="$<TARGET_FILE:dlsm_mpi_probe>")
  foreach(tag IN LISTS T_TAGS)
    add_test(NAME slurm.${T_PREFIX}.${tag} COMMAND ${target} "[${tag}]")
    set_tests_properties(slurm.${T_PREFIX}.${tag} PROPERTIES
      LABELS "slurm" PROCESSORS ${T_PROCESSORS} TIMEOUT ${T_TIMEOUT} ENVIRONMENT "${DLSM_MPI_TEST_ENV}")
  endforeach()
endfunction()

dlsm_add_slurm_test(test_slurm_fixture test_slurm_fixture.cpp PREFIX fixture TIMEOUT 90
  TAGS bring-up bring-up-failure exit-code mpi controller-restart teardown)

# The Slurm backend end to end (test_slurm_jobs.cpp): dlsmd --backend slurm, the real client
# and solver under srun, one cluster and daemon per case.
find_package(cppzmq REQUIRED)
# The cases that run the solver's ranks take both cores (PROCESSORS 2), as the integration tests
# do; the others mostly wait on Slurm.
dlsm_add_slurm_test(test_slurm_jobs test_slurm_jobs.cpp PREFIX jobs TIMEOUT 600 PROCESSORS 2
  TAGS flow cancel fail walltime daemon-restart ctld-restart pending
  LIBS dlsm_client cppzmq hdf5::hdf5)
foreach(tag poll-cost server-start lost-reply)
  add_test(NAME slurm.jobs.${tag} COMMAND test_slurm_jobs "[${tag}]")
  set_tests_properties(slurm.jobs.${tag} PROPERTIES
    LABELS "slurm" PROCESSORS 1 TIMEOUT 300 ENVIRONMENT "${DLSM_MPI_TEST_ENV}")
endforeach()
target_include_directories(test_slurm_jobs PRIVATE ${PROJECT_SOURCE_DIR}/tests/integration)
add_dependencies(test_slurm_jobs dlsm dlsmd dlsm-solve)
target_compile_definitions(test_slurm_jobs PRIVATE
  DLSM_CLIENT_EXE="$<TARGET_FILE:dlsm>"
  DLSM_DAEMON_EXE="$<TARGET_FILE:dlsmd>"
  DLSM_SOLVER_EXE="$<TARGET_FILE:dlsm-solve>")
