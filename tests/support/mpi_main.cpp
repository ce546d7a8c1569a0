// Catch2 main for MPI tests (MFEM style): initialises MPI, lets every rank run every test, and
// reports only on rank 0. Tests must reduce their checked condition across ranks before
// REQUIRE so that all ranks take the same branch.
#define CATCH_CONFIG_RUNNER
#include <catch2/catch.hpp>
#include <mpi.h>

#include <cstdio>
#include <unistd.h>

int main(int argc, char** argv) {
    int provided = 0;
    MPI_Init_thread(&argc, &argv, MPI_THREAD_FUNNELED, &provided);
    int rank = 0;
    MPI_Comm_rank(MPI_COMM_WORLD, &rank);
    Catch::Session session;
    if (rank != 0) {
        // Other ranks stay silent unless a test fails on them.
        session.configData().reporterName = "compact";
    }
    int result = session.run(argc, argv);
    int worst = 0;
    MPI_Allreduce(&result, &worst, 1, MPI_INT, MPI_MAX, MPI_COMM_WORLD);
    MPI_Finalize();
    return worst;
}
