// The threaded passes' share queues (physics/share_queue.hpp): every share is claimed exactly
// once, by its owner or by a thread that has run out of its own, whatever the interleaving.
#include <atomic>
#include <cstdint>
#include <latch>
#include <thread>
#include <vector>

#include <catch2/catch.hpp>

#include "dlsm/physics/share_queue.hpp"

using dlsm::physics::ShareQueues;

namespace {

struct Claims {
    std::vector<std::atomic<int>> count; // per share: how many claims
    explicit Claims(std::size_t shares) : count(shares) {}
};

void drain(ShareQueues& q, std::size_t t, std::size_t nt, Claims& c, int work) {
    std::uint64_t s = 0;
    volatile std::uint64_t sink = 0;
    while (q.next(t, nt, s)) {
        c.count[s].fetch_add(1);
        for (int k = 0; k < work; ++k)
            sink = sink + std::uint64_t(k); // a slower thread
    }
}

} // namespace

TEST_CASE("a thread that has run out takes the others' shares from their back ends", "[shares]") {
    const std::uint64_t per = 8;
    ShareQueues q(3);
    for (std::size_t t = 0; t < 3; ++t)
        q.reset(t, t * per, (t + 1) * per);
    // Thread 0 takes its first share and stalls; thread 2 takes two of its own and stalls.
    std::uint64_t s = 99;
    REQUIRE(q.next(0, 3, s));
    CHECK(s == 0);
    REQUIRE(q.next(2, 3, s));
    CHECK(s == 16);
    REQUIRE(q.next(2, 3, s));
    CHECK(s == 17);
    // Thread 1 runs its own from the front, then thread 2's and thread 0's from their backs.
    std::vector<std::uint64_t> order;
    while (q.next(1, 3, s))
        order.push_back(s);
    const std::vector<std::uint64_t> expected{8,  9,  10, 11, 12, 13, 14, 15, 23, 22, 21,
                                              20, 19, 18, 7,  6,  5,  4,  3,  2,  1};
    CHECK(order == expected);
    CHECK_FALSE(q.next(0, 3, s)); // nothing is left for the stalled threads
    CHECK_FALSE(q.next(2, 3, s));
}

TEST_CASE("concurrent claims: every share exactly once", "[shares]") {
    for (const std::size_t nt : {std::size_t(2), std::size_t(3), std::size_t(8)}) {
        for (int round = 0; round < 20; ++round) {
            const std::size_t per = 64;
            ShareQueues q(nt);
            for (std::size_t t = 0; t < nt; ++t)
                q.reset(t, t * per, (t + 1) * per);
            Claims c(nt * per);
            std::latch start{std::ptrdiff_t(nt)};
            std::vector<std::thread> threads;
            for (std::size_t t = 0; t < nt; ++t) {
                threads.emplace_back([&, t] {
                    start.arrive_and_wait();
                    drain(q, t, nt, c, t == 0 ? 20000 : 0); // thread 0 slow: the others steal
                });
            }
            for (auto& th : threads)
                th.join();
            int once = 0;
            for (auto& n : c.count)
                once += n.load() == 1;
            INFO(nt << " threads, round " << round);
            CHECK(once == int(nt * per));
        }
    }
}
