# solver/: the DLSM physics (dlsm_physics: no MPI, no files), the MPI layer (dlsm_parallel),
# the run driver (dlsm_solver: model loading, output, checkpoints) and the dlsm-solve executable.

add_library(dlsm_physics STATIC
  physics/src/comm.cpp
  physics/src/contacts.cpp
  physics/src/halo.cpp
  physics/src/local_model.cpp
  physics/src/micro_params.cpp
  physics/src/preflight.cpp
  physics/src/reduce.cpp
  physics/src/simulation.cpp
  physics/src/structured.cpp
)
# The structured vector kernels, one translation unit per instruction set (GCC vector
# extensions), chosen at run time by the CPU (structured.cpp): a default build runs AVX-512 or
# AVX2 code where the CPU has it. Only structured_simd_<isa>.cpp get the set's flags, and they
# share no function with the rest by linkage (structured_simd.hpp).
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
  target_sources(dlsm_physics PRIVATE physics/src/structured_simd_base.cpp)
  target_compile_definitions(dlsm_physics PRIVATE DLSM_SC_VECTORS)
  set_source_files_properties(physics/src/structured_simd_base.cpp PROPERTIES COMPILE_OPTIONS -Wno-psabi)
  if(CMAKE_SYSTEM_PROCESSOR MATCHES "x86_64|AMD64")
    target_sources(dlsm_physics PRIVATE physics/src/structured_simd_avx2.cpp
                                        physics/src/structured_simd_avx512.cpp)
    target_compile_definitions(dlsm_physics PRIVATE DLSM_SC_X86)
    set_source_files_properties(physics/src/structured_simd_avx2.cpp PROPERTIES
                                COMPILE_OPTIONS "-mavx2;-Wno-psabi")
    set_source_files_properties(physics/src/structured_simd_avx512.cpp PROPERTIES
                                COMPILE_OPTIONS "-mavx512f;-Wno-psabi")
  endif()
endif()
target_include_directories(dlsm_physics PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/physics/include)
target_link_libraries(dlsm_physics PUBLIC dlsm_model OpenMP::OpenMP_CXX)
# GCC's straight-line (SLP) vectoriser packs the per-particle accumulators of the bond loops
# (force, τ, virial) into vectors kept in stack memory, so every bond waits on a load-add-store
# chain; without it they stay in registers (same operations per value: same bits).
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
  set_source_files_properties(physics/src/simulation.cpp PROPERTIES COMPILE_OPTIONS -fno-tree-slp-vectorize)
  # (structured_simd_*.cpp: -Wno-psabi because their vector types live in internal functions
  # only: the ABI note GCC prints for them concerns no interface.)
endif()

# The MPI layer: all MPI calls of the solver.
add_library(dlsm_parallel STATIC parallel/src/mpi_comm.cpp)
target_include_directories(dlsm_parallel PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/parallel/include)
target_link_libraries(dlsm_parallel PUBLIC dlsm_physics MPI::MPI_CXX)

# The run driver (no MPI: it talks through physics::Comm).
add_library(dlsm_solver STATIC driver/src/solve.cpp)
target_include_directories(dlsm_solver PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/driver/include)
target_link_libraries(dlsm_solver PUBLIC dlsm_physics dlsm_results PRIVATE spdlog::spdlog fmt::fmt)

add_executable(dlsm-solve app/solve_main.cpp)
target_link_libraries(dlsm-solve PRIVATE dlsm_solver dlsm_parallel CLI11::CLI11 spdlog::spdlog)
target_compile_definitions(dlsm-solve PRIVATE DLSM_VERSION="${PROJECT_VERSION}")
install(TARGETS dlsm-solve RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})

# The structured vector kernels timed alone (bench/solver/kernels.cpp, bench/README.md): not
# built by default and never part of the test run.
add_executable(dlsm-kernel-bench EXCLUDE_FROM_ALL ${PROJECT_SOURCE_DIR}/bench/solver/kernels.cpp)
target_include_directories(dlsm-kernel-bench PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/physics/src)
target_link_libraries(dlsm-kernel-bench PRIVATE dlsm_physics)
