// The structured SC-18 vector kernels alone (solver/physics/src/structured_simd.inc), timed over
// a synthetic n × n × n block: what the kernels cost without the passes' driver (plans, block
// views, break handling, the skew and general loops) — the difference from the solver's region
// timers is the driver's share. Never part of the test run; bench/README.md shows how to read it.
//
//   cmake --build build/bench --target dlsm-kernel-bench
//   taskset -c 0 build/bench/solver/dlsm-kernel-bench [CELLS=100] [SET=best] [ROUNDS=5]
//
// Every particle from the first interior one to the last runs as if regular (unmasked: all 18
// partners at the lattice offsets; the surface's partners wrap into neighbouring rows, which
// changes no cost), then once more as masked blocks (all bonds present). The values are
// arbitrary (no physics is checked here: tests/solver/test_structured.cpp does that); each
// kernel reads and writes the arrays the solver's do, of the same sizes.
#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include "structured_simd.hpp"

using namespace dlsm::physics::sc;

namespace {

// The canonical SC-18 directions (structured_common.hpp's kDir, whose header is internal to
// the kernels' translation units).
constexpr int kDirs[18][3] = {{0, -1, -1}, {-1, 0, -1}, {0, 0, -1}, {1, 0, -1}, {0, 1, -1},
                              {-1, -1, 0}, {0, -1, 0},  {1, -1, 0}, {-1, 0, 0}, {1, 0, 0},
                              {-1, 1, 0},  {0, 1, 0},   {1, 1, 0},  {0, -1, 1}, {-1, 0, 1},
                              {0, 0, 1},   {1, 0, 1},   {0, 1, 1}};

double seconds_since(std::chrono::steady_clock::time_point t0) {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

} // namespace

int main(int argc, char** argv) {
    const int cells = argc > 1 ? std::atoi(argv[1]) : 100;
    const std::string want = argc > 2 ? argv[2] : "best";
    const int rounds = argc > 3 ? std::atoi(argv[3]) : 5;
    if (cells < 4 || rounds < 1) {
        std::fprintf(
            stderr,
            "usage: dlsm-kernel-bench [CELLS >= 4] [avx512|avx2|base|best] [ROUNDS >= 1]\n");
        return 2;
    }
    const SimdKernels* k = nullptr;
    for (const SimdKernels* s : {simd_avx512(), simd_avx2(), simd_base()}) {
        if (s == nullptr)
            continue;
#if defined(__x86_64__) && defined(__GNUC__)
        const std::string name = s->name;
        if (name == "avx512" && !__builtin_cpu_supports("avx512f"))
            continue;
        if (name == "avx2" && !__builtin_cpu_supports("avx2"))
            continue;
#endif
        if (want == "best" || want == s->name) {
            k = s;
            break;
        }
    }
    if (k == nullptr) {
        std::fprintf(
            stderr, "dlsm-kernel-bench: kernel set \"%s\" not compiled in or not run by this CPU\n",
            want.c_str());
        return 2;
    }
    const std::size_t n = std::size_t(cells) * std::size_t(cells) * std::size_t(cells);
    const double a = 1e-3;
    std::vector<double> u(3 * n), strain(6 * n), f(3 * n), w(6 * n);
    for (std::size_t i = 0; i < u.size(); ++i)
        u[i] = 1e-9 * std::sin(double(i));
    for (std::size_t i = 0; i < strain.size(); ++i)
        strain[i] = 1e-6 * std::cos(double(i));
    std::array<double, 54> d{}, nrm{};
    std::array<std::int64_t, 18> off{};
    for (int b = 0; b < 18; ++b) {
        const double len = std::sqrt(double(kDirs[b][0] * kDirs[b][0] + kDirs[b][1] * kDirs[b][1] +
                                            kDirs[b][2] * kDirs[b][2]));
        for (int c = 0; c < 3; ++c) {
            const std::size_t at = 3 * std::size_t(b) + std::size_t(c);
            d[at] = a * kDirs[b][c];
            nrm[at] = kDirs[b][c] / len;
        }
        off[std::size_t(b)] =
            kDirs[b][0] + std::int64_t(cells) * (kDirs[b][1] + std::int64_t(cells) * kDirs[b][2]);
    }
    std::vector<std::uint32_t> mask(n, (1u << 18) - 1), lsq(n, 0), brk(n + 8);
    const std::array<double, 6> a_inv{
        1 / (10 * a * a), 1 / (10 * a * a), 1 / (10 * a * a), 0, 0, 0};
    SimdView v;
    v.u = u.data();
    v.strain = strain.data();
    v.strain_out = strain.data();
    v.f = f.data();
    v.w = w.data();
    v.w_stride = n;
    v.d = d.data();
    v.n = nrm.data();
    v.off = off.data();
    v.mask = mask.data();
    v.lsq = lsq.data();
    v.a_inv_table = a_inv.data();
    SimdBond c;
    c.kn = 7.2e6;
    c.ks = 1.2e6;
    c.inv_u = 1.0; // (nothing breaks: |u_n| ≪ 1 m)
    c.c_tau = 0.125 * c.ks * a * a;
    c.can_break = true;
    const int lanes = k->lanes;
    const unsigned all = (1u << lanes) - 1u;
    const std::size_t lo = std::size_t(cells) * std::size_t(cells) + std::size_t(cells) + 1,
                      hi = n - lo;
    const std::size_t blocks = (hi - lo) / std::size_t(lanes);
    double energy[kMaxLanes], skew[3 * kMaxLanes];
    struct Kernel {
        const char* name;
        std::vector<double> s;
    };
    std::vector<Kernel> rows = {{"strain", {}},         {"bond, regular form", {}},
                                {"shear", {}},          {"bond, normal only", {}},
                                {"strain, masked", {}}, {"bond, per-bond masked", {}},
                                {"shear, masked", {}}};
    for (int r = 0; r < rounds; ++r) {
        auto time = [&](std::size_t row, auto&& body) {
            const auto t0 = std::chrono::steady_clock::now();
            for (std::size_t b = 0; b < blocks; ++b)
                body(lo + b * std::size_t(lanes));
            rows[row].s.push_back(seconds_since(t0));
        };
        time(0, [&](std::size_t i) { k->strain(v, a_inv.data(), i, all, false); });
        time(1, [&](std::size_t i) {
            k->bond_regular(v, c, a_inv.data(), i, all, brk.data() + i - lo, energy);
        });
        time(2, [&](std::size_t i) { k->shear(v, i, all, false); });
        time(3, [&](std::size_t i) {
            k->bond_normal(v, c, a_inv.data(), i, all, brk.data() + i - lo, energy, nullptr, false);
        });
        time(4, [&](std::size_t i) { k->strain(v, a_inv.data(), i, all, true); });
        time(5, [&](std::size_t i) {
            k->bond_shear(v, c, a_inv.data(), i, all, brk.data() + i - lo, energy, skew, true);
        });
        time(6, [&](std::size_t i) { k->shear(v, i, all, true); });
    }
    std::printf("%s kernels (%d lanes), %d^3 = %zu particles, %zu blocks, median of %d rounds\n",
                k->name, lanes, cells, n, blocks, rounds);
    std::printf("%-24s %10s %14s %12s\n", "kernel", "ms/sweep", "ns/particle", "ns/block");
    for (Kernel& row : rows) {
        std::sort(row.s.begin(), row.s.end());
        const double s = row.s[row.s.size() / 2];
        std::printf("%-24s %10.2f %14.2f %12.1f\n", row.name, 1e3 * s,
                    1e9 * s / double(blocks * std::size_t(lanes)), 1e9 * s / double(blocks));
    }
    return 0;
}
