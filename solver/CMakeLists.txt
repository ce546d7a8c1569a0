# solver/: the DLSM physics (dlsm_physics: no MPI, no files), the MPI layer (dlsm_parallel),
# the run driver (dlsm_solver: model loading, output, checkpoints) and the dlsm-solve executable.

add_library(dlsm_physics STATIC
  physics/src/comm.cpp
  physics/src/contacts.cpp
  physics/src/halo.cpp
  physics/src/local_model.cpp
  physics/src/micro_params.cpp
  physics/src/reduce.cpp
  physics/src/simulation.cpp
)
target_include_directories(dlsm_physics PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/physics/include)
target_link_libraries(dlsm_physics PUBLIC dlsm_common OpenMP::OpenMP_CXX)
