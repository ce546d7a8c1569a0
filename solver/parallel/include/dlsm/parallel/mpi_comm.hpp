#pragma once
// The MPI implementation of the physics' communication verbs. All MPI calls of the solver are
// in this layer (solver/parallel); the physics and the driver see only physics::Comm.

#include <mpi.h>

#include "dlsm/physics/comm.hpp"

namespace dlsm::parallel {

class MpiComm final : public physics::Comm {
public:
    explicit MpiComm(MPI_Comm comm = MPI_COMM_WORLD);
    int rank() const override { return rank_; }
    int size() const override { return size_; }
    // MPI_Sendrecv (MPI_PROC_NULL for −1): never deadlocks on the halo's pairwise pattern.
    void exchange(int dest, const std::vector<std::byte>& send, int src,
                  std::vector<std::byte>& recv, int tag) override;
    void sum(double* values, int n) override;
    void sum(std::int64_t* values, int n) override;
    void max(double* values, int n) override;
    void min(double* values, int n) override;
    void max(std::int64_t* values, int n) override;
    void barrier();
    // Ends every rank of the job with `code` (for failures not seen by all ranks).
    [[noreturn]] void abort(int code);

private:
    MPI_Comm comm_;
    int rank_ = 0;
    int size_ = 1;
};

// RAII MPI_Init_thread / MPI_Finalize for executables.
class MpiSession {
public:
    MpiSession(int& argc, char**& argv);
    ~MpiSession();
    MpiSession(const MpiSession&) = delete;
    MpiSession& operator=(const MpiSession&) = delete;
};

} // namespace dlsm::parallel
