// SC-18 structured kernels of the three bond passes (simulation.hpp, "Structured kernels").
//
// Contract. For a particle whose bond copies are SC-18 lattice directions in canonical order
// (the order of sorted partner ids in a lattice numbered x fastest, then y, then z: what every
// builder writes away from periodic wraps) and share one bond material, these kernels compute
// what the general loops of simulation.cpp compute, with the same operations in the same order
// on every non-zero term: the bond vectors are the canonical d = a·s (s ∈ {−1, 0, 1}³, snapped
// in sc_setup), so every product with a zero component of d or n is an exact zero that the
// general loop adds and these kernels skip. The accumulators (force, τ, B, Σd) start at +0 and
// so are never −0, which makes x + (±0) = x exact: the stored results (u, v, f, strain, W, bond
// states) are bit for bit those of the general loops (tests/solver/test_structured.cpp). Which
// kernel serves a particle therefore changes nothing, and runs on any ranks and threads still
// agree bit for bit.
//
// Classes (sc_class_, per owned particle; named by sc::Class): 0 the general loops; 1 the scalar
// kernels here (bonds a canonical subset, present ones marked in bonds_.lattice.mask); 2 "regular":
// all 18 bonds, all intact, partners at the fixed local offsets i + bonds_.lattice.off[K] (an
// interior particle of this rank's lattice block; 3: the same but with a partner elsewhere, e.g. a
// ghost: scalar kernels; 4: some bonds absent — a surface particle — or broken, the present ones at
// the offsets (a broken bond is a masked-out lane of the strain and shear passes and, in the bond
// pass, a masked compression-only contact, as in the scalar kernel); 5 and 6: as 2 and 4 with the
// partners at a second offset set, sc_alt_offsets_, the plane next to a cut whose partners across
// it are the ghost plane; 7 and 8: as 2 and 4 with the partners at the particle's own offset set
// sc_sets_[sc_set_[i]], shared by consecutive particles whose offsets agree — an x-row of a body
// whose rows vary in length or are interrupted, a disc, a tunnel, where the first interior
// particle's offsets hold for one row only): consecutive class-2 and class-4 particles (class-5 and
// class-6 ones, class-7 and class-8 ones of one set) run as one vector of lanes (masked if a lane
// lacks a bond: an absent bond adds +0, as a skipped one does), each lane doing the scalar kernel's
// operations in the same order (structured_simd.inc, compiled once per instruction set — AVX-512 8
// lanes, AVX2 4, the default set 2 — and chosen at run time for the CPU: set_structured_simd). The
// IEEE operations are the same in every set, so the choice changes no bit either.
//
// Regular form. The exception to the contract: in the energy shear form, a regular particle
// (classes 2, 3, 5 and 7: all 18 bonds intact, a valid A⁻¹, an elastic or brittle law; class 3,
// which sc_classify no longer assigns since class 7 takes its particles, is kept as the scalar
// kernels' name for it) evaluates τ_i in closed form
// (structured_common.hpp, regular_own/regular_add), with the vector kernel (classes 2, 5, 7) or the
// scalar one here (class 3, or a class-2 particle that fills no vector): the same operations,
// so the same bits, and which particles are regular does not depend on the ranks, so runs on
// any layout still agree bit for bit (tests/mpi/test_parallel's frictionless problem). A
// particle with a bond that breaks this step takes the per-bond kernel for that step.
//
// Every step takes these kernels unless it measures the virial, has a macroscopic strain or
// friction slip (the recording step and the set-up's linearised operator included) and
// only when no law softens and no shear law is set (an intact bond has D_n = D_s = 0, so
// k_eff = k).
#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <functional>
#include <limits>
#include <stdexcept>
#include <string>
#include <utility>

#ifdef _OPENMP
#include <omp.h>
#endif

#include "dlsm/physics/share_queue.hpp"
#include "dlsm/physics/simulation.hpp"
#include "structured_common.hpp"
#include "structured_simd.hpp"

namespace dlsm::physics {

using namespace sc;

namespace {

bool g_structured = true;

// Per-particle constants of the bond pass (one bond material per structured particle).
struct BondConsts {
    double kn = 0, ks = 0;
    const DamageEvaluator* law = nullptr;
    bool can_break = false; // false in the linearised operator
    bool contacts = false;  // broken bonds as contacts (false in the linearised operator)
    bool energy_form = true;
    bool record = false; // strain energy per particle (history rows)
    double inv_u = 0;    // 1/u* (regular form's break test)
    double c_tau = 0;    // ⅛ k_s a² (regular form)
};

// ---- scalar kernels: one particle, its present bonds in canonical order -----------------------
// `slot` walks the particle's bond copies from 0: bond K, when present (bit K of `mask`), is copy
// slot of the row (partner: Bonds::row's view, state: the row's first copy on).

struct StrainAcc {
    double b[9] = {0, 0, 0, 0, 0, 0, 0, 0, 0};
};

template <int K>
DLSM_INLINE void strain_bond(StrainAcc& acc, std::uint32_t mask, std::uint32_t& slot,
                             const double* u, const double* ui, const std::int32_t* partner,
                             const std::uint8_t* state, const BondGeometry* g) {
    constexpr unsigned M = kMask<K>;
    if (!((mask >> K) & 1u))
        return;
    const std::uint32_t k = slot++;
    if (state[k] == kBroken)
        return;
    const double* uj = u + 3 * std::size_t(partner[k]);
    const double du[3] = {uj[0] - ui[0], uj[1] - ui[1], uj[2] - ui[2]};
    add_outer_m<M>(acc.b, du, g[K].d.data());
}

template <std::size_t... K>
DLSM_INLINE void strain_all(StrainAcc& acc, std::uint32_t mask, std::uint32_t slot, const double* u,
                            const double* ui, const std::int32_t* partner,
                            const std::uint8_t* state, const BondGeometry* g,
                            std::index_sequence<K...>) {
    (strain_bond<int(K)>(acc, mask, slot, u, ui, partner, state, g), ...);
}

struct BondAcc {
    double f[3] = {0, 0, 0};
    double tau[6] = {0, 0, 0, 0, 0, 0};
    double energy = 0; // J (record only)
    std::int64_t broke = 0;
};

// One bond copy of bond_pass (general loop) with D_n = D_s = 0 on intact bonds.
template <int K, bool kShear>
DLSM_INLINE void bond_bond(BondAcc& acc, const BondConsts& c, std::uint32_t mask,
                           std::uint32_t& slot, const double* u, const double* ui,
                           const double* strain, const double* ei, const std::int32_t* partner,
                           std::uint8_t* state, const BondGeometry* g) {
    constexpr unsigned M = kMask<K>;
    if (!((mask >> K) & 1u))
        return;
    const std::uint32_t k = slot++;
    const std::size_t j = std::size_t(partner[k]);
    const double* uj = u + 3 * j;
    const double* d = g[K].d.data();
    const double* nrm = g[K].n.data();
    double du[3];
    delta_m<M>(du, uj, ui, 0.0);
    const double un = dotm<M>(du, nrm);
    double fk[3] = {0, 0, 0};            // only components in M are non-zero (energy form)
    auto normal_force = [&](double fn) { // F = f_n n on the components in M
        if constexpr (has<M, 0>())
            fk[0] = fn * nrm[0];
        if constexpr (has<M, 1>())
            fk[1] = fn * nrm[1];
        if constexpr (has<M, 2>())
            fk[2] = fn * nrm[2];
    };
    bool pair_shear = false;
    double us[3] = {0, 0, 0};
    if (state[k] == kIntact) {
        if constexpr (kShear) {
            const double* ej = strain + 6 * j;
            shear_deformation<M>(
                us, ei, [&](int c) { return ej[c]; }, d, nrm, 0.0);
        }
        if (un > 0 && c.can_break && std::max(0.0, c.law->damage(un)) >= 1.0) {
            state[k] = kBrokenNow; // eqs. 7–11: D = 1
            ++acc.broke;
        } else {
            const double fn = c.kn * un; // eq. 4 with D = 0
            normal_force(fn);
            if (c.record)
                acc.energy += bond_energy<kShear>(fn, un, c.ks, us);
            if constexpr (kShear) {
                if (c.energy_form) {
                    add_tau<M>(acc.tau, 0.5 * c.ks, us, d, [](double x) { return x; });
                } else {
                    pair_shear = true; // eq. 5 as a pair force: every component
                }
            }
        }
    }
    if (state[k] != kIntact && c.contacts && un < 0) {
        // A broken bond is a compression-only contact with the normal stiffness.
        const double fn = c.kn * un;
        normal_force(fn);
        if (c.record)
            acc.energy += 0.5 * 0.5 * fn * un;
    }
    if (pair_shear) {
        for (int r = 0; r < 3; ++r)
            acc.f[r] += fk[r] + c.ks * us[r];
        return;
    }
    if constexpr (has<M, 0>())
        acc.f[0] += fk[0];
    if constexpr (has<M, 1>())
        acc.f[1] += fk[1];
    if constexpr (has<M, 2>())
        acc.f[2] += fk[2];
}

template <bool kShear, std::size_t... K>
DLSM_INLINE void bond_all(BondAcc& acc, const BondConsts& c, std::uint32_t mask, std::uint32_t slot,
                          const double* u, const double* ui, const double* strain, const double* ei,
                          const std::int32_t* partner, std::uint8_t* state, const BondGeometry* g,
                          std::index_sequence<K...>) {
    (bond_bond<int(K), kShear>(acc, c, mask, slot, u, ui, strain, ei, partner, state, g), ...);
}

// Regular form of one particle's bond pass (energy shear form, all 18 bonds intact; partners
// through the bond list): per bond the operations of structured_simd.inc's vregular_bond.
struct RegularAcc {
    double f[3] = {0, 0, 0};
    double s[6];
    double energy = 0;
    bool breaks = false;
};

template <int K>
DLSM_INLINE void regular_bond(RegularAcc& acc, const BondConsts& c, std::uint32_t o,
                              const double* u, const double* ui, const double* strain,
                              const double* ei, const std::int32_t* partner,
                              const BondGeometry* g) {
    constexpr unsigned M = kMask<K>;
    const std::size_t j = std::size_t(partner[o + std::uint32_t(K)]);
    const double* nrm = g[K].n.data();
    double du[3];
    delta_m<M>(du, u + 3 * j, ui, 0.0);
    const double un = dotm<M>(du, nrm);
    const double* ej = strain + 6 * j;
    if (c.can_break && un > 0.0 && un * c.inv_u >= 1.0)
        acc.breaks = true;
    const double fn = c.kn * un;
    if (c.record) {
        double us[3];
        shear_deformation<M>(
            us, ei, [&](int k) { return ej[k]; }, g[K].d.data(), nrm, 0.0);
        acc.energy += bond_energy<true>(fn, un, c.ks, us);
    }
    if constexpr (has<M, 0>())
        acc.f[0] += fn * nrm[0];
    if constexpr (has<M, 1>())
        acc.f[1] += fn * nrm[1];
    if constexpr (has<M, 2>())
        acc.f[2] += fn * nrm[2];
    regular_add<K>(acc.s, [&](int k) { return ej[k]; });
}

template <std::size_t... K>
DLSM_INLINE void regular_all(RegularAcc& acc, const BondConsts& c, std::uint32_t o, const double* u,
                             const double* ui, const double* strain, const double* ei,
                             const std::int32_t* partner, const BondGeometry* g,
                             std::index_sequence<K...>) {
    (regular_bond<int(K)>(acc, c, o, u, ui, strain, ei, partner, g), ...);
}

struct ShearAcc {
    double f[3] = {0, 0, 0};
    double sum_d[3] = {0, 0, 0};
};

// F_i += S_j d over the bonds of the least-squares set; S = sym W component-major (ShearWField).
template <int K>
DLSM_INLINE void shear_bond(ShearAcc& acc, std::uint32_t mask, std::uint32_t& slot, const double* w,
                            std::size_t stride, const std::int32_t* partner,
                            const std::uint8_t* state, const BondGeometry* g) {
    constexpr unsigned M = kMask<K>;
    if (!((mask >> K) & 1u))
        return;
    const std::uint32_t k = slot++;
    if (state[k] == kBroken)
        return;
    const double* wj = w + std::size_t(partner[k]);
    const double* d = g[K].d.data();
    for (int r = 0; r < 3; ++r) {
        double row[3] = {0, 0, 0};
        if constexpr (has<M, 0>())
            row[0] = wj[std::size_t(kVoigtOf[r][0]) * stride];
        if constexpr (has<M, 1>())
            row[1] = wj[std::size_t(kVoigtOf[r][1]) * stride];
        if constexpr (has<M, 2>())
            row[2] = wj[std::size_t(kVoigtOf[r][2]) * stride];
        acc.f[r] += dotm<M>(row, d);
    }
    if constexpr (has<M, 0>())
        acc.sum_d[0] += d[0];
    if constexpr (has<M, 1>())
        acc.sum_d[1] += d[1];
    if constexpr (has<M, 2>())
        acc.sum_d[2] += d[2];
}

template <std::size_t... K>
DLSM_INLINE void shear_all(ShearAcc& acc, std::uint32_t mask, std::uint32_t slot, const double* w,
                           std::size_t stride, const std::int32_t* partner,
                           const std::uint8_t* state, const BondGeometry* g,
                           std::index_sequence<K...>) {
    (shear_bond<int(K)>(acc, mask, slot, w, stride, partner, state, g), ...);
}

// Lane checks of a block from b, branch-free over its lanes.
template <class T> bool lanes_equal(const T* x, std::size_t b, int lanes) {
    unsigned diff = 0;
    for (int l = 1; l < lanes; ++l)
        diff |= unsigned(x[b + std::size_t(l)] != x[b]);
    return diff == 0;
}
// The lanes from b are all class c (no lane lacks a bond: c = 2 or 5).
bool all_class(const std::uint8_t* cls, std::size_t b, int lanes, unsigned c) {
    unsigned diff = 0;
    for (int l = 0; l < lanes; ++l)
        diff |= unsigned(cls[b + std::size_t(l)] ^ c);
    return diff == 0;
}

// The lanes [first, lanes) of a block as kernel write bits.
unsigned fresh_lanes(int lanes, int first) {
    return ((1u << lanes) - 1u) & ~((1u << first) - 1u);
}
unsigned all_lanes(int lanes) {
    return (1u << lanes) - 1u;
}

// What a block returns when its lanes cannot run as one vector: they then run one by one.
constexpr std::int64_t kNotBlock = -1;

// Runs the kernels over [lo, hi): `scalar(i)` for particles of class ≥ 1 that run alone,
// `block(b, first)` for `lanes` consecutive particles from b in one run (a maximal span of equal
// non-zero key(i): one offset set) of which lanes [first, lanes) are new (a run's last, overlapping
// vector recomputes lanes the previous one did: `block` writes only the new ones' results and
// counts only their breaks), or kNotBlock if they cannot run as one vector (then `scalar` each, and
// `block` must have written nothing); lanes = 0: no vectors. Returns the sum of what they
// return. kWholeSpans: a block does not end inside a span of lanes lacking bonds (key.lacks) that
// goes on past it — it ends where the span starts, recomputing lanes of the block before, so the
// span runs in one block: in the bond pass a block with such lanes runs two kernels (the
// regular one and the per-bond one), and the two ends of neighbouring x-rows are such a span.
template <bool kWholeSpans, class Key, class Scalar, class Block>
std::int64_t sweep_range(std::size_t lo, std::size_t hi, const std::uint8_t* cls, int lanes,
                         Key key, Scalar& scalar, Block& block) {
    std::int64_t total = 0;
    const std::size_t nl = std::size_t(lanes);
    std::size_t i = lo;
    while (i < hi) {
        const std::int64_t k = key(i);
        if (k == 0) {
            if (cls[i] != 0)
                total += scalar(i);
            ++i;
            continue;
        }
        std::size_t e = i;
        while (e < hi && key(e) == k)
            ++e;
        if (nl > 0 && e - i >= nl) {
            auto one = [&](std::size_t b, int first) {
                const std::int64_t r = block(b, first);
                if (r != kNotBlock) {
                    total += r;
                } else {
                    for (int l = first; l < lanes; ++l)
                        total += scalar(b + std::size_t(l));
                }
            };
            std::size_t b = i;
            while (b + nl <= e) {
                if constexpr (kWholeSpans) {
                    const std::size_t end = b + nl;
                    if (end < e && key.lacks(end) && key.lacks(end - 1)) {
                        std::size_t s = end - 1;
                        while (s > b && key.lacks(s - 1))
                            --s;
                        if (s > b && s >= i + nl) {
                            one(s - nl, int(nl - (s - b)));
                            b = s;
                            continue;
                        }
                    }
                }
                one(b, 0);
                b += nl;
            }
            if (b < e)
                one(e - nl, int(nl - (e - b)));
            i = e;
            continue;
        }
        for (; i < e; ++i)
            total += scalar(i);
    }
    return total;
}

// ---- Plans ----
// A pass's sweep of the classes (sweep_range), recorded once (Simulation::sc_plan) and replayed
// by every pass until a class changes: its decisions (which particles run alone, where the
// blocks start and which of their lanes are new) do not depend on the pass, only on the classes.
// A block of lanes that are all class 2 (or all 5) with one A⁻¹ and one bond material is
// "plain": the pass knows its view and constants without looking at its lanes, and consecutive
// plain blocks are one entry. Any other block is looked at when it runs (and may still run lane
// by lane). Each particle is computed exactly once; which thread runs which entry changes no
// result.
constexpr std::uint16_t kPlanRun = 32; // blocks per plain entry at most (the threads' grain)
// Particles per scalar entry at most, the same grain: an entry runs in the share it starts in, so
// a longer one (it was up to 65,535: a disc whose particles all ran the scalar kernels was one
// entry) is one thread's work while the others wait at the pass's end.
constexpr std::uint16_t kScalarRun = 64;

// Runs the plan's entries [lo, hi): scalar(i), block(b, first) (kNotBlock: its new lanes by
// scalar) and plain(entry); returns the sum of what they return.
template <class Scalar, class Block, class Plain>
DLSM_INLINE std::int64_t run_entries(const sc::PlanEntry* plan, std::size_t lo, std::size_t hi,
                                     int lanes, Scalar& scalar, Block& block, Plain& plain) {
    std::int64_t total = 0;
    for (std::size_t e = lo; e < hi; ++e) {
        const sc::PlanEntry& p = plan[e];
        switch (p.kind) {
        case sc::PlanEntry::kScalar:
            for (std::size_t k = 0; k < p.count; ++k)
                total += scalar(std::size_t(p.b) + k);
            break;
        case sc::PlanEntry::kBlock: {
            const std::int64_t r = block(std::size_t(p.b), int(p.first));
            if (r != kNotBlock) {
                total += r;
            } else {
                for (int l = p.first; l < lanes; ++l) {
                    total += scalar(std::size_t(p.b) + std::size_t(l));
                }
            }
            break;
        }
        default:
            total += plain(p);
        }
    }
    return total;
}

// Runs range(lo, hi) over the owned particles [0, n) cut into parts, each exactly once, and
// returns the sum of what it returns. Threaded: thread t owns the contiguous t-th of the
// particles (the split of the other, static, per-particle loops, so each thread finds the data it
// last wrote in its own caches) cut into up to 8 shares; it runs its shares from the front, then
// takes what is left of the others' from their back ends. A thread on a slower CPU (virtual
// CPUs of one machine can differ much in speed at the same moment) thus hands work over instead
// of the others waiting for it at the pass's end. Each share writes only its own particles; which
// thread runs a share changes no result. (The alternatives tried, and what they measured:
// bench/README.md, "Figures quoted from the code".)
template <class Range>
std::int64_t for_shares(std::size_t n, [[maybe_unused]] bool threaded, Range range) {
    std::int64_t total = 0;
#ifdef _OPENMP
    if (threaded && omp_get_max_threads() > 1) {
        ShareQueues queues{std::size_t(omp_get_max_threads())};
#pragma omp parallel reduction(+ : total)
        {
            const auto nt = std::size_t(omp_get_num_threads()),
                       t = std::size_t(omp_get_thread_num());
            // shares per thread: up to 8, each ≥ 64 particles (share s: [n s / S, n (s + 1) / S))
            const std::uint64_t per = std::clamp<std::uint64_t>(std::uint64_t(n) / (64 * nt), 1, 8);
            const std::uint64_t shares = per * nt;
            queues.reset(t, t * per, (t + 1) * per);
#pragma omp barrier
            std::uint64_t s = 0;
            while (queues.next(t, nt, s)) {
                total += range(std::size_t(n * s / shares), std::size_t(n * (s + 1) / shares));
            }
        }
        return total;
    }
#endif
    total += range(0, n);
    return total;
}

// The plan over the owned particles [0, n): a share of particles runs the entries that start in
// it (for_shares).
template <class Scalar, class Block, class Plain>
std::int64_t run_plan(const std::vector<sc::PlanEntry>& plan, std::size_t n, bool threaded,
                      int lanes, Scalar scalar, Block block, Plain plain) {
    // the first entry starting at or after particle i
    auto start = [&](std::size_t i) {
        auto before = [&](const sc::PlanEntry& p) { return std::size_t(p.b) < i; };
        return std::size_t(std::partition_point(plan.begin(), plan.end(), before) - plan.begin());
    };
    return for_shares(n, threaded, [&](std::size_t lo, std::size_t hi) {
        return run_entries(plan.data(), start(lo), start(hi), lanes, scalar, block, plain);
    });
}

// Run key of particle i: classes 2 and 4 vectorise together (a block with a class-4 lane is
// masked), and so do 5 and 6 (their partners at the other offset set), and 7 and 8 of one
// offset set (sc_set_), each apart from the others.
struct VectorKey {
    const std::uint8_t* cls;
    const std::uint32_t* set;
    std::int64_t operator()(std::size_t i) const {
        const std::uint8_t c = cls[i];
        if (c == kRegularRow || c == kMaskedRow)
            return 3 + std::int64_t(set[i]);
        return c == kRegular || c == kMasked ? 1 : (c == kRegularAlt || c == kMaskedAlt ? 2 : 0);
    }
    bool lacks(std::size_t i) const { // (a lane lacking bonds)
        const std::uint8_t c = cls[i];
        return c == kMasked || c == kMaskedAlt || c == kMaskedRow;
    }
};

// ---- choice of the vector kernels ----
// The compiled-in sets, best first (nullptr entries: not compiled for this target).
std::vector<const SimdKernels*> simd_sets() {
    std::vector<const SimdKernels*> sets;
    for (const SimdKernels* k : {simd_avx512(), simd_avx2(), simd_base()}) {
        if (k != nullptr)
            sets.push_back(k);
    }
    return sets;
}

// Whether this CPU (and its operating system) runs the set.
bool cpu_runs(const SimdKernels& k) {
    const std::string name = k.name;
#if defined(__x86_64__) && defined(__GNUC__)
    __builtin_cpu_init();
    if (name == "avx512")
        return __builtin_cpu_supports("avx512f");
    if (name == "avx2")
        return __builtin_cpu_supports("avx2");
#endif
    return name == "base";
}

const SimdKernels* pick_simd(const std::string& want) {
    for (const SimdKernels* k : simd_sets()) {
        if ((want.empty() || want == k->name) && cpu_runs(*k))
            return k;
    }
    return nullptr;
}

// The kernels in use: the best set this CPU runs unless DLSM_SIMD or set_structured_simd says
// otherwise ("none": the scalar kernels serve regular particles too).
struct SimdChoice {
    bool chosen = false;
    const SimdKernels* kernels = nullptr;
};
SimdChoice g_simd;

const SimdKernels* active_simd() {
    if (!g_simd.chosen) {
        const char* env = std::getenv("DLSM_SIMD");
        set_structured_simd(env != nullptr && *env != 0 ? env : "auto");
    }
    return g_simd.kernels;
}

} // namespace

void set_structured_kernels(bool on) {
    g_structured = on;
}

void set_structured_simd(const std::string& name) {
    std::vector<std::string> runs{"auto", "none"};
    for (const SimdKernels* k : simd_sets()) {
        if (cpu_runs(*k))
            runs.push_back(k->name);
    }
    if (name == "auto" || name == "none") {
        g_simd = {true, name == "auto" ? pick_simd("") : nullptr};
        return;
    }
    const SimdKernels* k = pick_simd(name);
    if (k == nullptr) {
        std::string list;
        for (const std::string& r : runs)
            list += (list.empty() ? "" : ", ") + r;
        throw std::invalid_argument(
            "structured vector kernels \"" + name +
            "\": not available on this CPU or in this build (available: " + list + ")");
    }
    g_simd = {true, k};
}

std::vector<std::string> structured_simd_available() {
    std::vector<std::string> names;
    for (const SimdKernels* k : simd_sets()) {
        if (cpu_runs(*k))
            names.emplace_back(k->name);
    }
    return names;
}

std::string structured_simd() {
    const SimdKernels* k = active_simd();
    return k == nullptr ? "none" : k->name;
}

void Simulation::sc_setup(const PackedColumn<std::uint32_t>& dir_index,
                          const PackedColumn<std::uint32_t>& copy_type) {
    sc_on_ = false;
    sc_regular_ = false;
    sc_class_.clear();
    bonds_.lattice.mask.clear();
    bonds_.lattice.type.clear();
    if (config_.lattice.type != LatticeType::SC18)
        return;
    // Canonical geometry d = a·s, n = d/|d|, with the operations the table uses.
    const double a = spacing_;
    for (int k = 0; k < 18; ++k) {
        const Vec3 d{double(kDir[k][0]) * a, double(kDir[k][1]) * a, double(kDir[k][2]) * a};
        sc_geom_[std::size_t(k)] = {d, (1.0 / norm(d)) * d};
        for (int c = 0; c < 3; ++c) {
            const std::size_t at = 3 * std::size_t(k) + std::size_t(c);
            sc_d_[at] = sc_geom_[std::size_t(k)].d[std::size_t(c)];
            sc_n_[at] = sc_geom_[std::size_t(k)].n[std::size_t(c)];
        }
    }
    // Snap the distinct bond vectors that are lattice vectors up to rounding to the canonical
    // ones: exact zeros where the lattice has them, the same vector in both copies of a bond.
    // A lattice row's copies of direction K take the first such entry (the same bits).
    const double tol = 1e-6 * a;
    std::vector<std::int8_t> dir_of(bonds_.d.table.size(), -1);
    bonds_.lattice.entry.fill(0);
    std::array<bool, 18> seen{};
    for (std::size_t e = 0; e < bonds_.d.table.size(); ++e) {
        const Vec3 d = bonds_.d.table[e].d;
        for (int k = 0; k < 18; ++k) {
            const Vec3& c = sc_geom_[std::size_t(k)].d;
            if (std::fabs(d[0] - c[0]) <= tol && std::fabs(d[1] - c[1]) <= tol &&
                std::fabs(d[2] - c[2]) <= tol) {
                bonds_.d.table[e] = sc_geom_[std::size_t(k)];
                dir_of[e] = std::int8_t(k);
                if (!seen[std::size_t(k)])
                    bonds_.lattice.entry[std::size_t(k)] = std::uint32_t(e);
                seen[std::size_t(k)] = true;
                break;
            }
        }
    }
    if (!g_structured || any_softening_ || any_shear_law_)
        return;
    const std::size_t n = particles_.n_owned;
    if (n > std::size_t(std::numeric_limits<std::uint32_t>::max()))
        return; // (plans: 32-bit indices)
    sc_class_.assign(n, kGeneral);
    bonds_.lattice.mask.assign(n, 0);
    bonds_.lattice.type.assign(n, 0);
    std::size_t structured = 0;
    for (std::size_t i = 0; i < n; ++i) {
        const std::uint32_t o = bonds_.offset[i], end = bonds_.offset[i + 1];
        if (end == o)
            continue;
        bool ok = true;
        int last = -1;
        std::uint32_t mask = 0;
        for (std::uint32_t k = o; k < end && ok; ++k) {
            const int dir = dir_of[dir_index[k]]; // NOLINT(bugprone-signed-char-misuse): -1 = none
            ok = dir > last && copy_type[k] == copy_type[o];
            last = dir;
            if (ok)
                mask |= 1u << dir;
        }
        if (ok) {
            sc_class_[i] = kCanonical;
            bonds_.lattice.mask[i] = mask;
            bonds_.lattice.type[i] = std::uint16_t(copy_type[o]);
            ++structured;
        }
    }
    sc_on_ = structured > 0;
    sc_general_ = n - structured;
    sc_plan_lanes_.fill(-1);
    if (!sc_on_) {
        sc_class_.clear();
        bonds_.lattice.mask.clear();
        bonds_.lattice.type.clear();
    }
    // (the offsets follow once partners can be resolved: sc_find_offsets; class 2 is assigned
    // by sc_classify once bond states and least-squares sets exist)
}

// The local offsets of the 18 partners of an interior particle: from the first particle with
// all 18 bonds whose partners are all owned (lattice order x fastest: i + s_x + n_x (s_y + n_y s_z)
// in the rank's block). resolve(i, k): the local index of copy k's partner.
void Simulation::sc_find_offsets(
    const std::function<std::int32_t(std::size_t, std::size_t)>& resolve) {
    sc_regular_ = false;
    if (!sc_on_)
        return;
    const std::size_t n = particles_.n_owned;
    auto& off = bonds_.lattice.off;
    for (std::size_t i = 0; i < n && !sc_regular_; ++i) {
        if (sc_class_[i] == sc::kGeneral || bonds_.lattice.mask[i] != kAllBonds)
            continue;
        const std::uint32_t o = bonds_.offset[i];
        bool owned = true;
        for (std::uint32_t k = 0; k < 18 && owned; ++k) {
            const std::int32_t j = resolve(i, o + k);
            owned = std::size_t(j) < n;
            off[k] = std::int64_t(j) - std::int64_t(i);
        }
        if (!owned)
            continue;
        sc_off_min_ = *std::min_element(off.begin(), off.end());
        sc_off_max_ = *std::max_element(off.begin(), off.end());
        sc_regular_ = true;
    }
    // The other offset set: of the first particle with all 18 bonds and a ghost partner (the
    // plane next to a cut: its partners across the cut are the ghost plane, at one shift from
    // the lattice offsets when the ghosts are held in lattice order; nothing is assumed here,
    // sc_classify checks each particle's partners).
    sc_alt_ = false;
    for (std::size_t i = 0; i < n && sc_regular_ && !sc_alt_; ++i) {
        if (sc_class_[i] == sc::kGeneral || bonds_.lattice.mask[i] != kAllBonds)
            continue;
        const std::uint32_t o = bonds_.offset[i];
        bool ghost = false;
        for (std::uint32_t k = 0; k < 18; ++k) {
            const std::int32_t j = resolve(i, o + k);
            ghost = ghost || std::size_t(j) >= n;
            sc_alt_offsets_[k] = std::int64_t(j) - std::int64_t(i);
        }
        if (!ghost || sc_alt_offsets_ == off)
            continue;
        sc_alt_min_ = *std::min_element(sc_alt_offsets_.begin(), sc_alt_offsets_.end());
        sc_alt_max_ = *std::max_element(sc_alt_offsets_.begin(), sc_alt_offsets_.end());
        sc_alt_ = true;
    }
}

// Classes 3 and 2 (regular) for the class-1 particles with all 18 bonds intact, a valid
// least-squares inverse and a law the regular kernels evaluate (elastic or brittle): a property
// of the particle alone, the same on any ranks (the regular form's bits depend on it). Class 2
// also has its partners at the offsets bonds_.lattice.off (vector kernels). Class 4: the same for a
// particle that lacks some bonds (a surface) or has broken ones (sc_live_: its intact bonds),
// partners at the offsets (masked vector kernels; per-bond τ, not the regular form). 5 and 6, 7
// and 8: the same at the other offset set, at the particle's own (sc_sets_). The others stay
// class 1. Called at set-up and after bond states were restored; commit_breaks moves a particle
// that lost a bond to its masked class (sc::masked_class), or to 1 if its A⁻¹ is no longer valid.
void Simulation::sc_classify() {
    if (!sc_on_)
        return;
    sc_plan_lanes_.fill(-1);
    const std::size_t n = particles_.n_owned;
    // (sc_set_ and sc_live_ are allocated only once some particle needs them: the first class-7
    // or -8 particle, the first broken bond; an elastic box holds neither)
    sc_set_.clear();
    sc_sets_.clear();
    sc_live_.clear();
    for (std::size_t i = 0; i < n; ++i) {
        if (sc_class_[i] == kGeneral)
            continue;
        sc_class_[i] = kCanonical;
        if (!particles_.lsq_ok(i))
            continue;
        const std::uint32_t o = bonds_.offset[i];
        const DamageEvaluator& law = bonds_.params[bonds_.lattice.type[i]].normal;
        if (law.can_break() && !law.brittle())
            continue;
        const std::uint32_t mask = bonds_.lattice.mask[i];
        Bonds::RowScratch scratch;
        const Bonds::Row r = bonds_.row(i, scratch);
        bool intact = true, at_offsets = sc_regular_, at_alt = sc_alt_;
        std::uint32_t k = o, live = 0;
        for (int dir = 0; dir < 18; ++dir) {
            if (((mask >> dir) & 1u) == 0)
                continue;
            intact = intact && bonds_.state[k] == kIntact;
            live |= std::uint32_t(bonds_.state[k] == kIntact) << dir;
            const std::int64_t j = std::int64_t(r.partner[k - o]);
            at_offsets = at_offsets && j == std::int64_t(i) + bonds_.lattice.off[std::size_t(dir)];
            at_alt = at_alt && j == std::int64_t(i) + sc_alt_offsets_[std::size_t(dir)];
            ++k;
        }
        if (live != mask) {
            if (sc_live_.empty())
                sc_live_.assign(bonds_.lattice.mask.begin(), bonds_.lattice.mask.end());
            sc_live_[i] = live;
        }
        if (at_offsets || at_alt) {
            const bool all = mask == kAllBonds && intact;
            sc_class_[i] =
                at_offsets ? (all ? kRegular : kMasked) : (all ? kRegularAlt : kMaskedAlt);
            continue;
        }
        // Classes 7 and 8: the particle's own offsets, in the previous particle's set when they
        // agree on the directions both have (the next one along an x-row), else in a new set.
        std::array<std::int64_t, 18> mine{};
        k = 0;
        for (int dir = 0; dir < 18; ++dir) {
            if ((mask >> dir) & 1u)
                mine[std::size_t(dir)] = std::int64_t(r.partner[k++]) - std::int64_t(i);
        }
        bool join = i > 0 && (sc_class_[i - 1] == kRegularRow || sc_class_[i - 1] == kMaskedRow);
        if (join) {
            const OffsetSet& set = sc_sets_[sc_set_[i - 1]];
            const std::uint32_t both = set.defined & mask;
            for (std::size_t dir = 0; dir < 18 && join; ++dir)
                join = ((both >> dir) & 1u) == 0 || set.off[dir] == mine[dir];
        }
        if (sc_set_.empty())
            sc_set_.assign(n, 0);
        if (join) {
            sc_set_[i] = sc_set_[i - 1];
        } else {
            sc_set_[i] = std::uint32_t(sc_sets_.size());
            sc_sets_.emplace_back();
        }
        OffsetSet& set = sc_sets_[sc_set_[i]];
        for (std::size_t dir = 0; dir < 18; ++dir) {
            if ((mask >> dir) & 1u)
                set.off[dir] = mine[dir];
        }
        set.defined |= mask;
        sc_class_[i] = mask == kAllBonds && intact ? kRegularRow : kMaskedRow;
    }
    for (OffsetSet& set : sc_sets_) {
        set.min = *std::min_element(set.off.begin(), set.off.end());
        set.max = *std::max_element(set.off.begin(), set.off.end());
    }
}

std::size_t Simulation::structured_particles(int cls) const {
    std::size_t count = 0;
    for (std::uint8_t f : sc_class_)
        count += cls < 0 ? f != 0 : f == cls;
    return count;
}

// `view` with the partners at the other offset set (classes 5 and 6).
SimdView Simulation::sc_alt_view(const SimdView& view) const {
    SimdView v = view;
    v.off = sc_alt_offsets_.data();
    return v;
}

// The view a plain plan entry runs with: `view`, `alt` (kPlainAlt) or `local` set to `view` at
// the entry's offset set (kPlainRow).
const SimdView& Simulation::sc_plain_view(const PlanEntry& p, const SimdView& view,
                                          const SimdView& alt, SimdView& local) const {
    if (p.kind == PlanEntry::kPlainAlt)
        return alt;
    if (p.kind != PlanEntry::kPlainRow)
        return view;
    local = view;
    local.off = sc_sets_[p.set].off.data();
    return local;
}

// The view the block of `lanes` particles from b runs with: its lanes share one offset set
// (classes 2 and 4: the lattice's, bonds_.lattice.off; 5 and 6: sc_alt_offsets_), and `masked` says
// whether some lane lacks a bond (class 4 or 6). A masked block reads u, ε and S at b + off[K] + l
// for every K and lane l, present bond or not, so all of those must be inside the local arrays
// (owned and ghosts). Near the arrays' ends (the first and last planes of a rank's block) a
// direction no lane has reads the block's own particles instead (off 0 in `local`: the values
// are masked out). nullptr: the window of a direction some lane has crosses an end (a block
// straddling the edge of the first or last plane, whose present partners are inside but whose
// absent ones are not): the block then runs lane by lane.
const sc::SimdView* Simulation::sc_block_view(const sc::SimdView& view, std::size_t b, int lanes,
                                              sc::SimdView& local,
                                              std::array<std::int64_t, 18>& off,
                                              bool& masked) const {
    const std::uint8_t c = sc_class_[b];
    const bool row = c == kRegularRow || c == kMaskedRow;
    const bool alt = !row && c >= kRegularAlt;
    masked =
        !all_class(sc_class_.data(), b, lanes, row ? kRegularRow : (alt ? kRegularAlt : kRegular));
    const OffsetSet* rs = row ? &sc_sets_[sc_set_[b]] : nullptr;
    const std::array<std::int64_t, 18>& set =
        row ? rs->off : (alt ? sc_alt_offsets_ : bonds_.lattice.off);
    const std::int64_t lo = row ? rs->min : (alt ? sc_alt_min_ : sc_off_min_);
    const std::int64_t hi = row ? rs->max : (alt ? sc_alt_max_ : sc_off_max_);
    const std::int64_t size = std::int64_t(particles_.size());
    const std::int64_t first = std::int64_t(b);
    if (!masked || (first + lo >= 0 && first + hi + lanes <= size)) {
        if (!alt && !row)
            return &view;
        local = view;
        local.off = set.data();
        return &local;
    }
    std::uint32_t present = 0;
    for (int l = 0; l < lanes; ++l)
        present |= bonds_.lattice.mask[b + std::size_t(l)];
    for (std::size_t k = 0; k < 18; ++k) {
        const std::int64_t o = set[k];
        if (first + o >= 0 && first + o + lanes <= size) {
            off[k] = o;
        } else if (((present >> k) & 1u) == 0) {
            off[k] = 0;
        } else {
            return nullptr;
        }
    }
    local = view;
    local.off = off.data();
    return &local;
}

// The view of this rank's arrays the vector kernels take (structured_simd.hpp).
SimdView Simulation::sc_view() {
    SimdView v;
    v.u = particles_.u.data()->data();
    // (ε is not allocated in a normal-springs-only run: no kernel reads or writes it then)
    v.strain_out = particles_.strain.empty() ? nullptr : particles_.strain.data()->data();
    v.strain = v.strain_out;
    v.f = particles_.f.data()->data();
    v.w = particles_.uses_shear_w ? particles_.shear_w.sym.data() : nullptr;
    v.w_stride = particles_.shear_w.stride;
    v.d = sc_d_.data();
    v.n = sc_n_.data();
    v.off = bonds_.lattice.off.data();
    v.mask = bonds_.lattice.mask.data();
    v.live = sc_live_.empty() ? v.mask : sc_live_.data(); // (no broken bond: the present ones)
    v.lsq = particles_.lsq.data();
    v.a_inv_table = particles_.a_inv_table.data()->data();
    // Σ d over the 18 intact bonds, added in canonical order as the scalar kernel adds it.
    for (int k = 0; k < 18; ++k) {
        for (int c = 0; c < 3; ++c) {
            if (kDir[k][c] != 0)
                v.sum_d[c] += sc_geom_[std::size_t(k)].d[std::size_t(c)];
        }
    }
    return v;
}

const std::vector<PlanEntry>& Simulation::sc_plan(bool whole_spans, int lanes) {
    const std::size_t n = particles_.n_owned;
    std::vector<PlanEntry>& plan = sc_plans_[whole_spans ? 1 : 0];
    int& built = sc_plan_lanes_[whole_spans ? 1 : 0];
    if (built == lanes)
        return plan;
    plan.clear();
    const std::uint8_t* const cls = sc_class_.data();
    const std::uint32_t* const lsq = particles_.lsq.data();
    const std::uint16_t* const type = bonds_.lattice.type.data();
    auto scalar = [&](std::size_t i) -> std::int64_t {
        if (!plan.empty() && plan.back().kind == PlanEntry::kScalar &&
            std::size_t(plan.back().b) + plan.back().count == i && plan.back().count < kScalarRun) {
            ++plan.back().count;
        } else {
            plan.push_back({std::uint32_t(i), 1, 0, PlanEntry::kScalar});
        }
        return 0;
    };
    // (one A⁻¹ and one material are implied for consecutive class-2 lanes — x-neighbours share
    // their x bond, hence its material, and all 18 intact bonds give one A⁻¹ — and checked anyway)
    const std::uint32_t* const set = sc_set_.data();
    auto block = [&](std::size_t b, int first) -> std::int64_t {
        const std::uint8_t c = cls[b];
        const bool plain = (c == kRegular || c == kRegularAlt || c == kRegularRow) &&
                           all_class(cls, b, lanes, c) && lanes_equal(lsq, b, lanes) &&
                           lanes_equal(type, b, lanes);
        if (!plain) {
            plan.push_back({std::uint32_t(b), 1, std::uint8_t(first), PlanEntry::kBlock});
            return 0;
        }
        const PlanEntry::Kind kind = c == kRegularAlt   ? PlanEntry::kPlainAlt
                                     : c == kRegularRow ? PlanEntry::kPlainRow
                                                        : PlanEntry::kPlain;
        const std::uint32_t s = kind == PlanEntry::kPlainRow ? set[b] : 0; // (one set: the key)
        if (first == 0 && !plan.empty()) {
            PlanEntry& last = plan.back();
            if (last.kind == kind && last.set == s && last.first == 0 && last.count < kPlanRun &&
                std::size_t(last.b) + std::size_t(last.count) * std::size_t(lanes) == b &&
                lsq[last.b] == lsq[b] && type[last.b] == type[b]) {
                ++last.count;
                return 0;
            }
        }
        plan.push_back({std::uint32_t(b), 1, std::uint8_t(first), kind, s});
        return 0;
    };
    const VectorKey key{cls, set};
    if (whole_spans)
        sweep_range<true>(0, n, cls, lanes, key, scalar, block);
    else
        sweep_range<false>(0, n, cls, lanes, key, scalar, block);
    built = lanes;
    return plan;
}

void Simulation::sc_strain_pass() {
    const std::size_t n = particles_.n_owned;
    const std::uint32_t* const offset = bonds_.offset.data();
    const std::uint8_t* const state = bonds_.state.data();
    const std::uint32_t* const mask = bonds_.lattice.mask.data();
    const BondGeometry* const g = sc_geom_.data();
    const double* const u = particles_.u.data()->data();
    auto scalar = [&](std::size_t i) -> std::int64_t {
        if (!particles_.lsq_ok(i)) {
            particles_.strain[i] = Sym6{};
            return 0;
        }
        StrainAcc acc;
        Bonds::RowScratch scratch;
        const Bonds::Row r = bonds_.row(i, scratch);
        strain_all(acc, mask[i], 0, u, u + 3 * i, r.partner, state + offset[i], g,
                   std::make_index_sequence<18>{});
        Mat3 bmat;
        for (int k = 0; k < 9; ++k)
            bmat[std::size_t(k)] = acc.b[k];
        particles_.strain[i] = sym_product(bmat, particles_.a_inv(i));
        return 0;
    };
    const SimdKernels* const simd = active_simd();
    const int lanes = simd == nullptr ? 0 : simd->lanes;
    const SimdView view = sc_view();
    const std::uint32_t* const lsq = particles_.lsq.data();
    auto block = [&](std::size_t i, int first) -> std::int64_t {
        bool masked = false;
        SimdView local;
        std::array<std::int64_t, 18> off;
        const SimdView* vw = sc_block_view(view, i, lanes, local, off, masked);
        if (vw == nullptr)
            return kNotBlock;
        const double* a_inv = lanes_equal(lsq, i, lanes) ? particles_.a_inv(i).data() : nullptr;
        simd->strain(*vw, a_inv, i, fresh_lanes(lanes, first), masked);
        return 0;
    };
    const SimdView alt_view = sc_alt_view(view);
    auto plain = [&](const PlanEntry& p) -> std::int64_t {
        SimdView local;
        const SimdView& vw = sc_plain_view(p, view, alt_view, local);
        const std::size_t b = p.b;
        const double* a_inv = particles_.a_inv(b).data();
        for (int k = 0; k < int(p.count); ++k) {
            simd->strain(vw, a_inv, b + std::size_t(k * lanes),
                         fresh_lanes(lanes, k == 0 ? int(p.first) : 0), false);
        }
        return 0;
    };
    run_plan(sc_plan(false, lanes), n, threaded_, lanes, scalar, block, plain);
}

template <bool kShear> std::int64_t Simulation::sc_bond_pass(bool linear, bool record) {
    const std::size_t n = particles_.n_owned;
    const std::uint32_t* const offset = bonds_.offset.data();
    std::uint8_t* const state = bonds_.state.data();
    const std::uint8_t* const cls = sc_class_.data();
    const std::uint32_t* const mask = bonds_.lattice.mask.data();
    const std::uint16_t* const type = bonds_.lattice.type.data(); // per particle
    const BondGeometry* const g = sc_geom_.data();
    const double* const u = particles_.u.data()->data();
    const double* const strain = kShear ? particles_.strain.data()->data() : nullptr;
    const bool energy_form = config_.solver.shear == ShearForm::Energy;
    const bool contacts = config_.solver.contacts && !linear;
    auto consts = [&](std::size_t i) {
        const BondParams& bp = bonds_.params[type[i]];
        BondConsts c;
        c.kn = bp.kn;
        c.ks = bp.ks;
        c.law = &bp.normal;
        c.can_break = !linear && bp.normal.can_break();
        c.contacts = contacts;
        c.energy_form = energy_form;
        c.record = record;
        c.inv_u = bp.normal.inv_u_ult();
        c.c_tau = 0.125 * bp.ks * spacing_ * spacing_;
        return c;
    };
    // Regular particles (classes 2, 3 and 5) take the regular form of the energy shear form unless
    // one of their bonds breaks this step (then the canonical kernel below: eqs. 7–11).
    const bool regular_form = kShear && energy_form;
    auto regular = [&](std::size_t i) {
        const BondConsts c = consts(i);
        RegularAcc acc;
        regular_own(acc.s, strain + 6 * i);
        Bonds::RowScratch scratch;
        const Bonds::Row r = bonds_.row(i, scratch);
        regular_all(acc, c, 0, u, u + 3 * i, strain, strain + 6 * i, r.partner, g,
                    std::make_index_sequence<18>{});
        if (acc.breaks)
            return false;
        particles_.f[i] = {acc.f[0], acc.f[1], acc.f[2]};
        if (record)
            thread_sums().strain.add(acc.energy);
        Sym6 tau;
        for (std::size_t k = 0; k < 6; ++k)
            tau[k] = c.c_tau * acc.s[k];
        particles_.shear_w.set(i, product(tau, particles_.a_inv(i)));
        return true;
    };
    auto canonical = [&](std::size_t i) -> std::int64_t {
        const BondConsts c = consts(i);
        BondAcc acc;
        Bonds::RowScratch scratch;
        const Bonds::Row r = bonds_.row(i, scratch);
        bond_all<kShear>(acc, c, mask[i], 0, u, u + 3 * i, strain,
                         kShear ? strain + 6 * i : nullptr, r.partner, state + offset[i], g,
                         std::make_index_sequence<18>{});
        particles_.f[i] = {acc.f[0], acc.f[1], acc.f[2]};
        if (record)
            thread_sums().strain.add(acc.energy);
        if constexpr (kShear) {
            if (energy_form) {
                const Sym6 tau{acc.tau[0], acc.tau[1], acc.tau[2],
                               acc.tau[3], acc.tau[4], acc.tau[5]};
                particles_.shear_w.set(i, particles_.lsq_ok(i) ? product(tau, particles_.a_inv(i))
                                                               : Mat3{});
            }
        }
        return acc.broke;
    };
    auto scalar = [&](std::size_t i) -> std::int64_t {
        if (regular_form &&
            (cls[i] == kRegular || cls[i] == kRegularScalar || cls[i] == kRegularAlt ||
             cls[i] == kRegularRow) &&
            regular(i))
            return 0;
        return canonical(i);
    };
    const SimdKernels* const simd = active_simd();
    const int lanes = simd == nullptr ? 0 : simd->lanes;
    const SimdView view = sc_view();
    const std::uint32_t* const lsq = particles_.lsq.data();
    // Lanes share one bond material (its constants are scalars); a block with a lane lacking
    // bonds (class 4) loads inside the arrays. In the regular form its class-2 lanes take the
    // regular kernel and the others the per-bond one, each writing only its own lanes. A⁻¹
    // enters only W (the energy form's τ).
    const bool uses_a_inv = kShear && energy_form;
    auto simd_bond = [&](std::size_t i) {
        const BondConsts c = consts(i);
        SimdBond sb;
        sb.kn = c.kn;
        sb.ks = c.ks;
        sb.inv_u = c.law->inv_u_ult();
        sb.can_break = c.can_break;
        sb.energy_form = energy_form;
        sb.record = record;
        sb.c_tau = c.c_tau;
        sb.contacts = c.contacts;
        return sb;
    };
    // The block of lanes from i (lanes [first, lanes) new) with its view, its class-2 (class-5)
    // lanes `reg`, its bond constants and its lanes' shared A⁻¹ (nullptr: each its own).
    auto run_block = [&](std::size_t i, int first, const SimdView& vw, bool masked, unsigned reg,
                         const SimdBond& sb, const double* shared_a_inv) -> std::int64_t {
        const unsigned fresh = fresh_lanes(lanes, first);
        const unsigned per_bond = regular_form ? fresh & ~reg : fresh;
        const unsigned regular_lanes = regular_form ? fresh & reg : 0u;
        std::int64_t broke = 0;
        double energy_lanes[kMaxLanes] = {};
        double* const energy = record ? energy_lanes : nullptr;
        auto add_energies = [&](unsigned lanes_written) {
            if (!record)
                return;
            ThreadSums& sums = thread_sums();
            for (int l = 0; l < lanes; ++l) {
                if ((lanes_written >> l) & 1u)
                    sums.strain.add(energy_lanes[l]);
            }
        };
        if (per_bond != 0) {
            std::uint32_t brk[kMaxLanes] = {};
            const double* a_inv = uses_a_inv ? shared_a_inv : particles_.a_inv(i).data();
            double skew[3 * kMaxLanes];
            const bool with_skew = uses_a_inv && particles_.shear_w.n_held > 0;
            (kShear ? simd->bond_shear : simd->bond_normal)(vw, sb, a_inv, i, per_bond, brk, energy,
                                                            with_skew ? skew : nullptr, masked);
            add_energies(per_bond);
            if (with_skew) {
                for (int l = 0; l < lanes; ++l) {
                    if (((per_bond >> l) & 1u) == 0)
                        continue;
                    particles_.shear_w.set_skew(i + std::size_t(l), {skew[l], skew[kMaxLanes + l],
                                                                     skew[2 * kMaxLanes + l]});
                }
            }
            for (int l = 0; l < lanes; ++l) {
                if (((per_bond >> l) & 1u) == 0 || brk[l] == 0)
                    continue;
                const std::size_t il = i + std::size_t(l);
                for (std::uint32_t k = 0; k < 18; ++k) {
                    if ((brk[l] >> k) & 1u) {
                        // copy slot of direction k: the present directions before it
                        const std::uint32_t before =
                            std::uint32_t(std::popcount(mask[il] & ((1u << k) - 1u)));
                        state[offset[il] + before] = kBrokenNow;
                        ++broke;
                    }
                }
            }
        }
        if (regular_lanes != 0) {
            std::uint32_t brk[kMaxLanes] = {};
            simd->bond_regular(vw, sb, shared_a_inv, i, regular_lanes, brk, energy);
            unsigned valid = regular_lanes; // (a lane with a break is redone, energy included)
            for (int l = 0; l < lanes; ++l) {
                if (((regular_lanes >> l) & 1u) == 0 || brk[l] == 0)
                    continue;
                valid &= ~(1u << l);
                broke += canonical(i + std::size_t(l));
            }
            add_energies(valid);
        }
        return broke;
    };
    auto block = [&](std::size_t i, int first) -> std::int64_t {
        if (!lanes_equal(type, i, lanes))
            return kNotBlock;
        unsigned reg = 0; // class-2 (class-5) lanes
        for (int l = 0; l < lanes; ++l) {
            const std::uint8_t c = cls[i + std::size_t(l)];
            reg |= unsigned(c == kRegular || c == kRegularAlt || c == kRegularRow) << l;
        }
        bool masked = false;
        SimdView local;
        std::array<std::int64_t, 18> off;
        const SimdView* vw = sc_block_view(view, i, lanes, local, off, masked);
        if (vw == nullptr)
            return kNotBlock;
        const double* shared_a_inv =
            lanes_equal(lsq, i, lanes) ? particles_.a_inv(i).data() : nullptr;
        return run_block(i, first, *vw, masked, reg, simd_bond(i), shared_a_inv);
    };
    // (the regular form runs two kernels on a block with lanes lacking bonds; the per-bond
    // form's one masked kernel costs the same for any lanes, so there a whole span gains nothing)
    const SimdView alt_view = sc_alt_view(view);
    auto plain = [&](const PlanEntry& p) -> std::int64_t {
        SimdView local;
        const SimdView& vw = sc_plain_view(p, view, alt_view, local);
        const std::size_t b = p.b;
        const SimdBond sb = simd_bond(b);
        const double* a_inv = particles_.a_inv(b).data();
        std::int64_t broke = 0;
        for (int k = 0; k < int(p.count); ++k) {
            broke += run_block(b + std::size_t(k * lanes), k == 0 ? int(p.first) : 0, vw, false,
                               all_lanes(lanes), sb, a_inv);
        }
        return broke;
    };
    return run_plan(sc_plan(regular_form, lanes), n, threaded_, lanes, scalar, block, plain);
}

template std::int64_t Simulation::sc_bond_pass<true>(bool, bool);
template std::int64_t Simulation::sc_bond_pass<false>(bool, bool);

void Simulation::sc_shear_pass() {
    const std::size_t n = particles_.n_owned;
    const std::uint32_t* const offset = bonds_.offset.data();
    const std::uint8_t* const state = bonds_.state.data();
    const std::uint32_t* const mask = bonds_.lattice.mask.data();
    const BondGeometry* const g = sc_geom_.data();
    const double* const w = particles_.shear_w.sym.data();
    const std::size_t stride = particles_.shear_w.stride;
    auto scalar = [&](std::size_t i) -> std::int64_t {
        ShearAcc acc;
        Bonds::RowScratch scratch;
        const Bonds::Row r = bonds_.row(i, scratch);
        shear_all(acc, mask[i], 0, w, stride, r.partner, state + offset[i], g,
                  std::make_index_sequence<18>{});
        const Vec3 sum_d{acc.sum_d[0], acc.sum_d[1], acc.sum_d[2]};
        Vec3 force{acc.f[0], acc.f[1], acc.f[2]};
        force += mul(particles_.shear_w.sym_of(i), sum_d);
        particles_.f[i] += force;
        return 0;
    };
    const SimdKernels* const simd = active_simd();
    const int lanes = simd == nullptr ? 0 : simd->lanes;
    const SimdView view = sc_view();
    auto block = [&](std::size_t i, int first) -> std::int64_t {
        bool masked = false;
        SimdView local;
        std::array<std::int64_t, 18> off;
        const SimdView* vw = sc_block_view(view, i, lanes, local, off, masked);
        if (vw == nullptr)
            return kNotBlock;
        simd->shear(*vw, i, fresh_lanes(lanes, first), masked);
        return 0;
    };
    const SimdView alt_view = sc_alt_view(view);
    auto plain = [&](const PlanEntry& p) -> std::int64_t {
        SimdView local;
        const SimdView& vw = sc_plain_view(p, view, alt_view, local);
        const std::size_t b = p.b;
        for (int k = 0; k < int(p.count); ++k) {
            simd->shear(vw, b + std::size_t(k * lanes),
                        fresh_lanes(lanes, k == 0 ? int(p.first) : 0), false);
        }
        return 0;
    };
    run_plan(sc_plan(false, lanes), n, threaded_, lanes, scalar, block, plain);
}

#ifndef DLSM_SC_X86
namespace sc {
const SimdKernels* simd_avx512() {
    return nullptr;
}
const SimdKernels* simd_avx2() {
    return nullptr;
}
} // namespace sc
#endif
#ifndef DLSM_SC_VECTORS
namespace sc {
const SimdKernels* simd_base() {
    return nullptr;
}
} // namespace sc
#endif

} // namespace dlsm::physics
