#include "dlsm/parallel/mpi_comm.hpp"

#include <climits>

#include "dlsm/base/error.hpp"

namespace dlsm::parallel {

namespace {

void check(int rc, const char* what) {
    if (rc != MPI_SUCCESS) {
        char text[MPI_MAX_ERROR_STRING];
        int len = 0;
        MPI_Error_string(rc, text, &len);
        throw Error(ErrorCode::Internal, std::string(what) + ": " + std::string(text, len));
    }
}

int count_of(std::size_t bytes) {
    if (bytes > std::size_t(INT_MAX)) {
        throw Error(ErrorCode::Internal, "halo message above 2 GiB; use more ranks");
    }
    return static_cast<int>(bytes);
}

} // namespace

MpiComm::MpiComm(MPI_Comm comm) : comm_(comm) {
    MPI_Comm_rank(comm_, &rank_);
    MPI_Comm_size(comm_, &size_);
}

void MpiComm::exchange(int dest, const std::vector<std::byte>& send, int src,
                       std::vector<std::byte>& recv, int tag) {
    check(MPI_Sendrecv(send.data(), dest < 0 ? 0 : count_of(send.size()), MPI_BYTE,
                       dest < 0 ? MPI_PROC_NULL : dest, tag, recv.data(),
                       src < 0 ? 0 : count_of(recv.size()), MPI_BYTE, src < 0 ? MPI_PROC_NULL : src,
                       tag, comm_, MPI_STATUS_IGNORE),
          "MPI_Sendrecv");
}

void MpiComm::sum(double* v, int n) {
    check(MPI_Allreduce(MPI_IN_PLACE, v, n, MPI_DOUBLE, MPI_SUM, comm_), "MPI_Allreduce");
}
void MpiComm::sum(std::int64_t* v, int n) {
    check(MPI_Allreduce(MPI_IN_PLACE, v, n, MPI_INT64_T, MPI_SUM, comm_), "MPI_Allreduce");
}
void MpiComm::max(double* v, int n) {
    check(MPI_Allreduce(MPI_IN_PLACE, v, n, MPI_DOUBLE, MPI_MAX, comm_), "MPI_Allreduce");
}
void MpiComm::min(double* v, int n) {
    check(MPI_Allreduce(MPI_IN_PLACE, v, n, MPI_DOUBLE, MPI_MIN, comm_), "MPI_Allreduce");
}
void MpiComm::max(std::int64_t* v, int n) {
    check(MPI_Allreduce(MPI_IN_PLACE, v, n, MPI_INT64_T, MPI_MAX, comm_), "MPI_Allreduce");
}

void MpiComm::barrier() {
    check(MPI_Barrier(comm_), "MPI_Barrier");
}

void MpiComm::abort(int code) {
    MPI_Abort(comm_, code);
    std::abort();
}

MpiSession::MpiSession(int& argc, char**& argv) {
    int provided = 0;
    MPI_Init_thread(&argc, &argv, MPI_THREAD_FUNNELED, &provided);
}

MpiSession::~MpiSession() {
    MPI_Finalize();
}

} // namespace dlsm::parallel
