#pragma once
// The communication verbs the physics may use. The physics never calls MPI: the parallel layer
// (solver/parallel, MpiComm) implements this interface over MPI; SelfComm below is the one-rank
// implementation (serial runs, unit tests), where a message to oneself is a copy.

#include <cstddef>
#include <cstdint>
#include <vector>

namespace dlsm::physics {

class Comm {
public:
    virtual ~Comm() = default;
    virtual int rank() const = 0;
    virtual int size() const = 0;

    // Sends `send` to rank `dest` and receives `recv.size()` bytes (the caller knows the size)
    // from rank `src`. Either rank may be −1: nothing is sent / received. Pairwise: the matching
    // ranks call it with the same tag at the same point of the program. dest == src == rank()
    // copies send into recv.
    virtual void exchange(int dest, const std::vector<std::byte>& send, int src,
                          std::vector<std::byte>& recv, int tag) = 0;

    // Collective over all ranks, in place, element-wise.
    virtual void sum(double* values, int n) = 0;
    virtual void sum(std::int64_t* values, int n) = 0;
    virtual void max(double* values, int n) = 0;
    virtual void min(double* values, int n) = 0;
    virtual void max(std::int64_t* values, int n) = 0;

    // Collective conveniences.
    double sum_of(double x) {
        sum(&x, 1);
        return x;
    }
    std::int64_t sum_of(std::int64_t x) {
        sum(&x, 1);
        return x;
    }
    double max_of(double x) {
        max(&x, 1);
        return x;
    }
    double min_of(double x) {
        min(&x, 1);
        return x;
    }
    bool any(bool b) {
        std::int64_t x = b ? 1 : 0;
        max(&x, 1);
        return x != 0;
    }
};

class SelfComm final : public Comm {
public:
    int rank() const override { return 0; }
    int size() const override { return 1; }
    void exchange(int dest, const std::vector<std::byte>& send, int src,
                  std::vector<std::byte>& recv, int tag) override;
    void sum(double*, int) override {}
    void sum(std::int64_t*, int) override {}
    void max(double*, int) override {}
    void min(double*, int) override {}
    void max(std::int64_t*, int) override {}
};

} // namespace dlsm::physics
