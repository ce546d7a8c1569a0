// A tiny MPI program for the Slurm tests (target dlsm_mpi_probe): where did each rank run?
// Prints one line per rank, "rank R size S nodeid ID node NAME sum T": R and S from MPI, ID
// and NAME from $SLURM_NODEID and $SLURMD_NODENAME ("-" when unset), T the sum of all ranks
// (an MPI_Allreduce: the ranks really talked). Exit 0.
//   mpi_probe --wait-term SECONDS   then waits up to SECONDS for SIGTERM: prints "rank R TERM"
//                                   and exits 42 when it came, exits 0 when the time ran out.
#include <mpi.h>
#include <signal.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <thread>

namespace {
volatile sig_atomic_t g_term = 0;
void on_term(int) {
    g_term = 1;
}
} // namespace

int main(int argc, char** argv) {
    MPI_Init(&argc, &argv);
    double wait_seconds = -1;
    if (argc == 3 && std::strcmp(argv[1], "--wait-term") == 0) {
        wait_seconds = std::atof(argv[2]);
        struct sigaction sa {};
        sa.sa_handler = on_term;
        sigaction(SIGTERM, &sa, nullptr);
    }
    int rank = 0, size = 0;
    MPI_Comm_rank(MPI_COMM_WORLD, &rank);
    MPI_Comm_size(MPI_COMM_WORLD, &size);
    int sum = 0;
    MPI_Allreduce(&rank, &sum, 1, MPI_INT, MPI_SUM, MPI_COMM_WORLD);
    const char* node_id = std::getenv("SLURM_NODEID");
    const char* node = std::getenv("SLURMD_NODENAME");
    std::printf("rank %d size %d nodeid %s node %s sum %d\n", rank, size, node_id ? node_id : "-",
                node ? node : "-", sum);
    std::fflush(stdout);
    if (wait_seconds >= 0) {
        const auto end =
            std::chrono::steady_clock::now() + std::chrono::duration<double>(wait_seconds);
        while (!g_term && std::chrono::steady_clock::now() < end)
            std::this_thread::sleep_for(std::chrono::milliseconds(20));
        if (g_term) {
            std::printf("rank %d TERM\n", rank);
            std::fflush(stdout);
            // No MPI_Finalize: the other ranks may be gone already; the exit code says it all.
            std::_Exit(42);
        }
    }
    MPI_Finalize();
    return 0;
}
