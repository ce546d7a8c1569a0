add_library(dlsm_test_main OBJECT support/catch_main.cpp)
target_link_libraries(dlsm_test_main PUBLIC Catch2::Catch2)
add_library(dlsm_test_mpi_main OBJECT support/mpi_main.cpp)
target_link_libraries(dlsm_test_mpi_main PUBLIC Catch2::Catch2 MPI::MPI_CXX)

add_subdirectory(common)
add_subdirectory(solver)
add_subdirectory(mpi)
add_subdirectory(client)
