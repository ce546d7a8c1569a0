#pragma once
// The work shares of one threaded pass (structured.cpp's sweep). Thread t owns the shares
// [t·per, (t+1)·per) of its contiguous part and runs them from the front; a thread that has run
// out takes what is left of the others' from their back ends. Each queue is its remaining
// [lo, hi) packed into one word (lo << 32 | hi) and changed only by compare-exchange, so every
// share is claimed exactly once whatever the threads' interleaving (tests/solver/
// test_share_queue.cpp). Which thread runs a share is left to timing; callers must not let it
// change a result.

#include <atomic>
#include <cstddef>
#include <cstdint>
#include <vector>

namespace dlsm::physics {

class ShareQueues {
public:
    explicit ShareQueues(std::size_t threads) : queues_(threads) {}

    // Thread t's own shares [first, last) (last − first < 2³²); every thread calls it before any
    // thread calls next (a barrier between).
    void reset(std::size_t t, std::uint64_t first, std::uint64_t last) {
        queues_[t].store(first << 32 | last, std::memory_order_relaxed);
    }

    // The next share for thread t of nt: its own from the front, else another thread's from the
    // back; false when no queue has one left.
    bool next(std::size_t t, std::size_t nt, std::uint64_t& share) {
        if (take(queues_[t], true, share))
            return true;
        for (std::size_t k = 1; k < nt; ++k) {
            if (take(queues_[(t + k) % nt], false, share))
                return true;
        }
        return false;
    }

private:
    static bool take(std::atomic<std::uint64_t>& queue, bool front, std::uint64_t& share) {
        std::uint64_t cur = queue.load(std::memory_order_relaxed);
        for (;;) {
            const std::uint64_t lo = cur >> 32, hi = cur & 0xffffffffu;
            if (lo >= hi)
                return false;
            const std::uint64_t next = front ? ((lo + 1) << 32 | hi) : (lo << 32 | (hi - 1));
            if (queue.compare_exchange_weak(cur, next, std::memory_order_relaxed)) {
                share = front ? lo : hi - 1;
                return true;
            }
        }
    }

    std::vector<std::atomic<std::uint64_t>> queues_;
};

} // namespace dlsm::physics
