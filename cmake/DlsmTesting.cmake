# Test helpers shared by every part's tests.
#
# dlsm_add_unit_test(<target> SOURCES <files...> LIBS <libs...> [LABELS <labels...>])
#   A Catch2 executable run once by ctest.
#
# dlsm_add_mpi_test(<target> SOURCES <files...> LIBS <libs...> RANKS <n...> [LABELS ...])
#   A Catch2 executable (its main initialises MPI, see tests/support/mpi_main.cpp) registered
#   once per rank count as <target>.np<N>, run under mpirun --oversubscribe. Root is allowed
#   (CI runs as root) through Open MPI's two environment variables.

set(DLSM_MPI_TEST_ENV
    "OMPI_ALLOW_RUN_AS_ROOT=1;OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1;OMPI_MCA_rmaps_base_oversubscribe=1;OMPI_MCA_btl=self,vader,tcp;OMPI_MCA_btl_vader_single_copy_mechanism=none;OMPI_MCA_mpi_yield_when_idle=1;OMP_WAIT_POLICY=passive;OMP_NUM_THREADS=1")

function(dlsm_add_unit_test target)
  cmake_parse_arguments(T "" "" "SOURCES;LIBS;LABELS" ${ARGN})
  add_executable(${target} ${T_SOURCES})
  target_link_libraries(${target} PRIVATE ${T_LIBS} dlsm_test_main Catch2::Catch2)
  add_test(NAME ${target} COMMAND ${target})
  set_tests_properties(${target} PROPERTIES LABELS "unit;${T_LABELS}"
                       ENVIRONMENT "OMP_NUM_THREADS=2;OMP_WAIT_POLICY=passive")
endfunction()

function(dlsm_add_mpi_test target)
  cmake_parse_arguments(T "" "" "SOURCES;LIBS;RANKS;LABELS" ${ARGN})
  add_executable(${target} ${T_SOURCES})
  target_link_libraries(${target} PRIVATE ${T_LIBS} dlsm_test_mpi_main Catch2::Catch2)
  foreach(np IN LISTS T_RANKS)
    add_test(NAME ${target}.np${np}
             COMMAND ${MPIEXEC_EXECUTABLE} ${MPIEXEC_NUMPROC_FLAG} ${np} --oversubscribe
                     ${MPIEXEC_PREFLAGS} $<TARGET_FILE:${target}> ${MPIEXEC_POSTFLAGS})
    set_tests_properties(${target}.np${np} PROPERTIES LABELS "mpi;${T_LABELS}"
                         PROCESSORS ${np} ENVIRONMENT "${DLSM_MPI_TEST_ENV}")
  endforeach()
endfunction()
