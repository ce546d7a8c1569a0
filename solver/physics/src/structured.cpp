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
// Classes (sc_cls_, per owned particle): 0 the general loops; 1 the scalar kernels here (bonds
// a canonical subset, present ones marked in sc_mask_); 2 "regular": all 18 bonds, all intact,
// partners at the fixed local offsets i + sc_off_[K] (an interior particle of this rank's
// lattice block): kLanes consecutive regular particles run as one vector of lanes, each lane
// doing the scalar kernel's operations in the same order.
//
// Every step takes these kernels unless it measures the virial, has a macroscopic strain or
// friction slip (the recording step and the set-up's linearised operator included) and
// only when no law softens and no shear law is set (an intact bond has D_n = D_s = 0, so
// k_eff = k).
#include <array>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <utility>

#ifdef _OPENMP
#include <omp.h>
#endif

#include "dlsm/physics/simulation.hpp"

#define DLSM_INLINE [[gnu::always_inline]] inline

namespace dlsm::physics {

namespace {

bool g_structured = true;

// The 18 SC-18 directions in canonical order: lexicographic in (s_z, s_y, s_x), the order of
// the partner ids i + s_x + n_x (s_y + n_y s_z) of a lattice numbered x fastest.
constexpr int kDir[18][3] = {
    {0, -1, -1}, {-1, 0, -1}, {0, 0, -1}, {1, 0, -1}, {0, 1, -1},
    {-1, -1, 0}, {0, -1, 0}, {1, -1, 0}, {-1, 0, 0}, {1, 0, 0}, {-1, 1, 0}, {0, 1, 0}, {1, 1, 0},
    {0, -1, 1}, {-1, 0, 1}, {0, 0, 1}, {1, 0, 1}, {0, 1, 1}};
constexpr std::uint32_t kAllBonds = (1u << 18) - 1;

// Bit c set: component c of direction K is non-zero.
template <int K>
constexpr unsigned kMask = (kDir[K][0] != 0 ? 1u : 0u) | (kDir[K][1] != 0 ? 2u : 0u) |
                           (kDir[K][2] != 0 ? 4u : 0u);

template <unsigned M, int C>
constexpr bool has() {
    return (M >> C) & 1u;
}

// Σ_c a_c b_c over the components in M, left to right: the 3-term dot() without its exact
// zero terms.
template <unsigned M, class A, class B>
DLSM_INLINE auto dotm(const A* a, const B* b) {
    if constexpr (M == 1u) return a[0] * b[0];
    else if constexpr (M == 2u) return a[1] * b[1];
    else if constexpr (M == 4u) return a[2] * b[2];
    else if constexpr (M == 3u) return a[0] * b[0] + a[1] * b[1];
    else if constexpr (M == 5u) return a[0] * b[0] + a[2] * b[2];
    else if constexpr (M == 6u) return a[1] * b[1] + a[2] * b[2];
    else return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

// Voigt index of tensor component (r, c) (xx yy zz yz xz xy).
constexpr int kVoigtOf[3][3] = {{0, 5, 4}, {5, 1, 3}, {4, 3, 2}};

// The per-bond pieces shared by the scalar kernels (T = double) and the vector ones (T = 8
// lanes), each written once so that both do the same operations.

// B += Δu ⊗ d (add_outer of math.hpp) without its zero products.
template <unsigned M, class T>
DLSM_INLINE void add_outer_m(T (&b)[9], const T (&du)[3], const double* d) {
    for (int r = 0; r < 3; ++r) {
        if constexpr (has<M, 0>()) b[3 * r + 0] += du[r] * d[0];
        if constexpr (has<M, 1>()) b[3 * r + 1] += du[r] * d[1];
        if constexpr (has<M, 2>()) b[3 * r + 2] += du[r] * d[2];
    }
}

// Δu = u_j − u_i on the components in M (the others stay `zero`: u_n needs only those).
template <unsigned M, class T>
DLSM_INLINE void delta_m(T (&du)[3], const T* uj, const T* ui, T zero) {
    du[0] = du[1] = du[2] = zero;
    if constexpr (has<M, 0>()) du[0] = uj[0] - ui[0];
    if constexpr (has<M, 1>()) du[1] = uj[1] - ui[1];
    if constexpr (has<M, 2>()) du[2] = uj[2] - ui[2];
}

// The bond's share of the strain energy (J, record only): ½ (½ f_n u_n + ½ k_s |û_s|²), the
// shear term only with kShear.
template <bool kShear, class T>
DLSM_INLINE T bond_energy(T fn, T un, double ks, const T (&us)[3]) {
    if constexpr (kShear) return 0.5 * (0.5 * fn * un + 0.5 * ks * (us[0] * us[0] + us[1] * us[1] + us[2] * us[2]));
    else return 0.5 * (0.5 * fn * un);
}

// Shear deformation (eq. 6): w = ½ ((ε_i + ε_j) d) with ε_b = ½(ε_i + ε_j), û_s = w − (w·n) n,
// from the Voigt components of ε_i and ε_j (ej(c): component c of the partner's).
template <unsigned M, class T, class Ej>
DLSM_INLINE void shear_deformation(T (&us)[3], const T* ei, Ej ej, const double* d,
                                   const double* nrm, T zero) {
    T w[3];
    for (int r = 0; r < 3; ++r) {
        T e[3] = {zero, zero, zero};
        if constexpr (has<M, 0>()) e[0] = ei[kVoigtOf[r][0]] + ej(kVoigtOf[r][0]);
        if constexpr (has<M, 1>()) e[1] = ei[kVoigtOf[r][1]] + ej(kVoigtOf[r][1]);
        if constexpr (has<M, 2>()) e[2] = ei[kVoigtOf[r][2]] + ej(kVoigtOf[r][2]);
        w[r] = 0.5 * dotm<M>(e, d);
    }
    const T t = dotm<M>(w, nrm);
    for (int r = 0; r < 3; ++r) us[r] = w[r];
    if constexpr (has<M, 0>()) us[0] = w[0] - t * nrm[0];
    if constexpr (has<M, 1>()) us[1] = w[1] - t * nrm[1];
    if constexpr (has<M, 2>()) us[2] = w[2] - t * nrm[2];
}

// Per-particle constants of the bond pass (one bond material per structured particle).
struct BondConsts {
    double kn = 0, ks = 0;
    const DamageEvaluator* law = nullptr;
    bool can_break = false; // false in the linearised operator
    bool contacts = false;  // broken bonds as contacts (false in the linearised operator)
    bool energy_form = true;
    bool record = false;    // strain energy per particle (history rows)
};

// ---- scalar kernels: one particle, its present bonds in canonical order -----------------------
// `slot` walks the particle's bond copies: bond K, when present (bit K of `mask`), is copy slot.

struct StrainAcc {
    double b[9] = {0, 0, 0, 0, 0, 0, 0, 0, 0};
};

template <int K>
DLSM_INLINE void strain_bond(StrainAcc& acc, std::uint32_t mask, std::uint32_t& slot, const double* u,
                             const double* ui, const std::int32_t* partner, const std::uint8_t* state,
                             const BondGeometry* g) {
    constexpr unsigned M = kMask<K>;
    if (!((mask >> K) & 1u)) return;
    const std::uint32_t k = slot++;
    if (state[k] == kBroken) return;
    const double* uj = u + 3 * std::size_t(partner[k]);
    const double du[3] = {uj[0] - ui[0], uj[1] - ui[1], uj[2] - ui[2]};
    add_outer_m<M>(acc.b, du, g[K].d.data());
}

template <std::size_t... K>
DLSM_INLINE void strain_all(StrainAcc& acc, std::uint32_t mask, std::uint32_t slot, const double* u,
                            const double* ui, const std::int32_t* partner, const std::uint8_t* state,
                            const BondGeometry* g, std::index_sequence<K...>) {
    (strain_bond<int(K)>(acc, mask, slot, u, ui, partner, state, g), ...);
}

struct BondAcc {
    double f[3] = {0, 0, 0};
    double tau[6] = {0, 0, 0, 0, 0, 0};
    double energy = 0; // J (record only)
    std::int64_t broke = 0;
};

// add_sym_outer(τ, s, û_s, d) of math.hpp without its zero products (d has zeros outside M).
template <unsigned M, class T, class Z>
DLSM_INLINE void add_tau(T (&tau)[6], double s, const T (&us)[3], const double* d, Z keep) {
    if constexpr (has<M, 0>()) tau[0] += keep(s * (us[0] * d[0]));
    if constexpr (has<M, 1>()) tau[1] += keep(s * (us[1] * d[1]));
    if constexpr (has<M, 2>()) tau[2] += keep(s * (us[2] * d[2]));
    if constexpr (has<M, 1>() && has<M, 2>()) tau[3] += keep(s * (0.5 * (us[1] * d[2] + us[2] * d[1])));
    else if constexpr (has<M, 2>()) tau[3] += keep(s * (0.5 * (us[1] * d[2])));
    else if constexpr (has<M, 1>()) tau[3] += keep(s * (0.5 * (us[2] * d[1])));
    if constexpr (has<M, 0>() && has<M, 2>()) tau[4] += keep(s * (0.5 * (us[0] * d[2] + us[2] * d[0])));
    else if constexpr (has<M, 2>()) tau[4] += keep(s * (0.5 * (us[0] * d[2])));
    else if constexpr (has<M, 0>()) tau[4] += keep(s * (0.5 * (us[2] * d[0])));
    if constexpr (has<M, 0>() && has<M, 1>()) tau[5] += keep(s * (0.5 * (us[0] * d[1] + us[1] * d[0])));
    else if constexpr (has<M, 1>()) tau[5] += keep(s * (0.5 * (us[0] * d[1])));
    else if constexpr (has<M, 0>()) tau[5] += keep(s * (0.5 * (us[1] * d[0])));
}

// One bond copy of bond_pass (general loop) with D_n = D_s = 0 on intact bonds.
template <int K, bool kShear>
DLSM_INLINE void bond_bond(BondAcc& acc, const BondConsts& c, std::uint32_t mask, std::uint32_t& slot,
                           const double* u, const double* ui, const double* strain, const double* ei,
                           const std::int32_t* partner, std::uint8_t* state, const BondGeometry* g) {
    constexpr unsigned M = kMask<K>;
    if (!((mask >> K) & 1u)) return;
    const std::uint32_t k = slot++;
    const std::size_t j = std::size_t(partner[k]);
    const double* uj = u + 3 * j;
    const double* d = g[K].d.data();
    const double* nrm = g[K].n.data();
    double du[3];
    delta_m<M>(du, uj, ui, 0.0);
    const double un = dotm<M>(du, nrm);
    double fk[3] = {0, 0, 0}; // only components in M are non-zero (energy form)
    auto normal_force = [&](double fn) { // F = f_n n on the components in M
        if constexpr (has<M, 0>()) fk[0] = fn * nrm[0];
        if constexpr (has<M, 1>()) fk[1] = fn * nrm[1];
        if constexpr (has<M, 2>()) fk[2] = fn * nrm[2];
    };
    bool pair_shear = false;
    double us[3] = {0, 0, 0};
    if (state[k] == kIntact) {
        if constexpr (kShear) {
            const double* ej = strain + 6 * j;
            shear_deformation<M>(us, ei, [&](int c) { return ej[c]; }, d, nrm, 0.0);
        }
        if (un > 0 && c.can_break && std::max(0.0, c.law->damage(un)) >= 1.0) {
            state[k] = kBrokenNow; // eqs. 7–11: D = 1
            ++acc.broke;
        } else {
            const double fn = c.kn * un; // eq. 4 with D = 0
            normal_force(fn);
            if (c.record) acc.energy += bond_energy<kShear>(fn, un, c.ks, us);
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
        if (c.record) acc.energy += 0.5 * 0.5 * fn * un;
    }
    if (pair_shear) {
        for (int r = 0; r < 3; ++r) acc.f[r] += fk[r] + c.ks * us[r];
        return;
    }
    if constexpr (has<M, 0>()) acc.f[0] += fk[0];
    if constexpr (has<M, 1>()) acc.f[1] += fk[1];
    if constexpr (has<M, 2>()) acc.f[2] += fk[2];
}

template <bool kShear, std::size_t... K>
DLSM_INLINE void bond_all(BondAcc& acc, const BondConsts& c, std::uint32_t mask, std::uint32_t slot,
                          const double* u, const double* ui, const double* strain, const double* ei,
                          const std::int32_t* partner, std::uint8_t* state, const BondGeometry* g,
                          std::index_sequence<K...>) {
    (bond_bond<int(K), kShear>(acc, c, mask, slot, u, ui, strain, ei, partner, state, g), ...);
}

struct ShearAcc {
    double f[3] = {0, 0, 0};
    double sum_d[3] = {0, 0, 0};
};

// F_i += W_j d over the bonds of the least-squares set; W component-major (Mat3Field).
template <int K>
DLSM_INLINE void shear_bond(ShearAcc& acc, std::uint32_t mask, std::uint32_t& slot, const double* w,
                            std::size_t stride, const std::int32_t* partner, const std::uint8_t* state,
                            const BondGeometry* g) {
    constexpr unsigned M = kMask<K>;
    if (!((mask >> K) & 1u)) return;
    const std::uint32_t k = slot++;
    if (state[k] == kBroken) return;
    const double* wj = w + std::size_t(partner[k]);
    const double* d = g[K].d.data();
    for (int r = 0; r < 3; ++r) {
        double row[3] = {0, 0, 0};
        if constexpr (has<M, 0>()) row[0] = wj[std::size_t(3 * r + 0) * stride];
        if constexpr (has<M, 1>()) row[1] = wj[std::size_t(3 * r + 1) * stride];
        if constexpr (has<M, 2>()) row[2] = wj[std::size_t(3 * r + 2) * stride];
        acc.f[r] += dotm<M>(row, d);
    }
    if constexpr (has<M, 0>()) acc.sum_d[0] += d[0];
    if constexpr (has<M, 1>()) acc.sum_d[1] += d[1];
    if constexpr (has<M, 2>()) acc.sum_d[2] += d[2];
}

template <std::size_t... K>
DLSM_INLINE void shear_all(ShearAcc& acc, std::uint32_t mask, std::uint32_t slot, const double* w,
                           std::size_t stride, const std::int32_t* partner, const std::uint8_t* state,
                           const BondGeometry* g, std::index_sequence<K...>) {
    (shear_bond<int(K)>(acc, mask, slot, w, stride, partner, state, g), ...);
}

// ---- vector kernels: kLanes consecutive regular particles ------------------------------------
// A skipped term of the scalar kernel is an added +0 here (see the file's contract).
#if defined(__GNUC__) && !defined(__clang__)
#define DLSM_SC_LANES 1
constexpr int kLanes = 8;
typedef double vd __attribute__((vector_size(8 * kLanes)));
typedef long long vm __attribute__((vector_size(8 * kLanes))); // comparison masks: −1 or 0

DLSM_INLINE vd vzero() { return vd{0, 0, 0, 0, 0, 0, 0, 0}; }
DLSM_INLINE vd broadcast(double x) { return vd{x, x, x, x, x, x, x, x}; }
// The lanes from i share one A⁻¹ entry (regular particles do: the same 18 intact bonds).
DLSM_INLINE bool same_lsq(const std::uint32_t* lsq, std::size_t i) {
    for (int l = 1; l < kLanes; ++l) {
        if (lsq[i + std::size_t(l)] != lsq[i]) return false;
    }
    return true;
}
DLSM_INLINE vd load_vd(const double* p) {
    vd v;
    std::memcpy(&v, p, sizeof v);
    return v;
}
DLSM_INLINE void store_vd(double* p, vd v) { std::memcpy(p, &v, sizeof v); }

// Transposed loads of kLanes consecutive records of S = 3 or 6 doubles (3 or 6 contiguous
// vector loads) into one vector per component, by constant two-input shuffles.
using Mask = std::array<long long, 8>;
// Step 1 of component c over records [0, R) (R = 8 for S = 3, 4 per half for S = 6): the
// lanes found in the first two vectors; step 2: those in the third.
constexpr Mask step_mask(int s, int c, int step) {
    Mask m{};
    const int records = s == 3 ? 8 : 4;
    for (int l = 0; l < 8; ++l) {
        if (l >= records) continue;
        const int pos = s * l + c, q = pos / 8, e = pos % 8;
        if (step == 1) m[std::size_t(l)] = q == 0 ? e : (q == 1 ? 8 + e : 0);
        else m[std::size_t(l)] = q == 2 ? 8 + e : l;
    }
    return m;
}
template <int S, int C>
DLSM_INLINE vd transposed(const vd* v) {
    constexpr Mask a = step_mask(S, C, 1), b = step_mask(S, C, 2);
    const vm m1 = {a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7]};
    const vm m2 = {b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]};
    if constexpr (S == 3) {
        return __builtin_shuffle(__builtin_shuffle(v[0], v[1], m1), v[2], m2);
    } else {
        const vd lo = __builtin_shuffle(__builtin_shuffle(v[0], v[1], m1), v[2], m2);
        const vd hi = __builtin_shuffle(__builtin_shuffle(v[3], v[4], m1), v[5], m2);
        return __builtin_shuffle(lo, hi, vm{0, 1, 2, 3, 8, 9, 10, 11});
    }
}
// x[c] = component c of the Vec3 records p[0 .. 3·kLanes).
DLSM_INLINE void load3(const double* p, vd (&x)[3]) {
    const vd v[3] = {load_vd(p), load_vd(p + 8), load_vd(p + 16)};
    x[0] = transposed<3, 0>(v);
    x[1] = transposed<3, 1>(v);
    x[2] = transposed<3, 2>(v);
}
// x[c] = component c of the Sym6 records p[0 .. 6·kLanes).
DLSM_INLINE void load6(const double* p, vd (&x)[6]) {
    const vd v[6] = {load_vd(p),      load_vd(p + 8),  load_vd(p + 16),
                     load_vd(p + 24), load_vd(p + 32), load_vd(p + 40)};
    x[0] = transposed<6, 0>(v);
    x[1] = transposed<6, 1>(v);
    x[2] = transposed<6, 2>(v);
    x[3] = transposed<6, 3>(v);
    x[4] = transposed<6, 4>(v);
    x[5] = transposed<6, 5>(v);
}
// Component c of lanes [first, kLanes) into records of S doubles at p.
template <int S>
DLSM_INLINE void store_lanes(double* p, int c, vd v, int first) {
    for (int l = first; l < kLanes; ++l) p[l * S + c] = v[l];
}

// sym(m · s) with the operations of math.hpp's sym_product.
DLSM_INLINE void sym_product_v(const vd (&m)[9], const vd (&s)[6], vd (&out)[6]) {
    auto ms = [&](int r, int c) {
        return m[3 * r + 0] * s[kVoigtOf[0][c]] + m[3 * r + 1] * s[kVoigtOf[1][c]] +
               m[3 * r + 2] * s[kVoigtOf[2][c]];
    };
    out[0] = ms(0, 0);
    out[1] = ms(1, 1);
    out[2] = ms(2, 2);
    out[3] = 0.5 * (ms(1, 2) + ms(2, 1));
    out[4] = 0.5 * (ms(0, 2) + ms(2, 0));
    out[5] = 0.5 * (ms(0, 1) + ms(1, 0));
}
// a · b of two symmetric tensors with the operations of math.hpp's product.
DLSM_INLINE void product_v(const vd (&a)[6], const vd (&b)[6], vd (&r)[9]) {
    for (int i = 0; i < 3; ++i) {
        for (int j = 0; j < 3; ++j) {
            r[3 * i + j] = a[kVoigtOf[i][0]] * b[kVoigtOf[0][j]] +
                           a[kVoigtOf[i][1]] * b[kVoigtOf[1][j]] +
                           a[kVoigtOf[i][2]] * b[kVoigtOf[2][j]];
        }
    }
}

template <int K>
DLSM_INLINE void vstrain_bond(vd (&b)[9], const double* u, const vd (&ui)[3], std::size_t i,
                              const std::int64_t* off, const BondGeometry* g) {
    constexpr unsigned M = kMask<K>;
    vd uj[3];
    load3(u + 3 * std::size_t(std::int64_t(i) + off[K]), uj);
    const vd du[3] = {uj[0] - ui[0], uj[1] - ui[1], uj[2] - ui[2]};
    add_outer_m<M>(b, du, g[K].d.data());
}
template <std::size_t... K>
DLSM_INLINE void vstrain_all(vd (&b)[9], const double* u, const vd (&ui)[3], std::size_t i,
                             const std::int64_t* off, const BondGeometry* g, std::index_sequence<K...>) {
    (vstrain_bond<int(K)>(b, u, ui, i, off, g), ...);
}

struct VBondAcc {
    vd f[3] = {vzero(), vzero(), vzero()};
    vd tau[6] = {vzero(), vzero(), vzero(), vzero(), vzero(), vzero()};
    vd energy = vzero(); // J (record only)
    vm brk = vm{0, 0, 0, 0, 0, 0, 0, 0}; // bit K: bond K broke this step
};

template <int K, bool kShear>
DLSM_INLINE void vbond_bond(VBondAcc& acc, const BondConsts& c, double inv_u, const double* u,
                            const double* strain, const vd (&ui)[3], const vd (&ei)[6], std::size_t i,
                            const std::int64_t* off, const BondGeometry* g) {
    constexpr unsigned M = kMask<K>;
    const std::size_t j0 = std::size_t(std::int64_t(i) + off[K]);
    const double* d = g[K].d.data();
    const double* nrm = g[K].n.data();
    vd uj[3];
    load3(u + 3 * j0, uj);
    vd du[3];
    delta_m<M>(du, uj, ui, vzero());
    const vd un = dotm<M>(du, nrm);
    vd us[3] = {vzero(), vzero(), vzero()};
    if constexpr (kShear) {
        vd ej[6];
        load6(strain + 6 * j0, ej);
        shear_deformation<M>(us, ei, [&](int c) { return ej[c]; }, d, nrm, vzero());
    }
    // Brittle: damage(u_n) = 1 exactly when u_n > 0 and u_n · (1/u*) ≥ 1 (damage_law.hpp).
    const vm brk = c.can_break ? vm((un > 0.0) & (un * inv_u >= 1.0)) : vm{0, 0, 0, 0, 0, 0, 0, 0};
    acc.brk |= brk & (1LL << K);
    const vd z = vzero();
    auto keep = [&](vd x) { return brk ? z : x; };
    const vd fn = c.kn * un;
    if (c.record) acc.energy += keep(bond_energy<kShear>(fn, un, c.ks, us));
    if (kShear && !c.energy_form) {
        for (int r = 0; r < 3; ++r) {
            const vd fk = ((M >> r) & 1u) ? fn * nrm[r] : z;
            acc.f[r] += keep(fk + c.ks * us[r]);
        }
        return;
    }
    if constexpr (has<M, 0>()) acc.f[0] += keep(fn * nrm[0]);
    if constexpr (has<M, 1>()) acc.f[1] += keep(fn * nrm[1]);
    if constexpr (has<M, 2>()) acc.f[2] += keep(fn * nrm[2]);
    if constexpr (kShear) add_tau<M>(acc.tau, 0.5 * c.ks, us, d, keep);
}
template <bool kShear, std::size_t... K>
DLSM_INLINE void vbond_all(VBondAcc& acc, const BondConsts& c, double inv_u, const double* u,
                           const double* strain, const vd (&ui)[3], const vd (&ei)[6], std::size_t i,
                           const std::int64_t* off, const BondGeometry* g, std::index_sequence<K...>) {
    (vbond_bond<int(K), kShear>(acc, c, inv_u, u, strain, ui, ei, i, off, g), ...);
}

template <int K>
DLSM_INLINE void vshear_bond(vd (&f)[3], const double* w, std::size_t stride, std::size_t i,
                             const std::int64_t* off, const BondGeometry* g) {
    constexpr unsigned M = kMask<K>;
    const double* wj = w + std::size_t(std::int64_t(i) + off[K]);
    const double* d = g[K].d.data();
    for (int r = 0; r < 3; ++r) {
        vd row[3] = {vzero(), vzero(), vzero()};
        if constexpr (has<M, 0>()) row[0] = load_vd(wj + std::size_t(3 * r + 0) * stride);
        if constexpr (has<M, 1>()) row[1] = load_vd(wj + std::size_t(3 * r + 1) * stride);
        if constexpr (has<M, 2>()) row[2] = load_vd(wj + std::size_t(3 * r + 2) * stride);
        f[r] += dotm<M>(row, d);
    }
}
template <std::size_t... K>
DLSM_INLINE void vshear_all(vd (&f)[3], const double* w, std::size_t stride, std::size_t i,
                            const std::int64_t* off, const BondGeometry* g, std::index_sequence<K...>) {
    (vshear_bond<int(K)>(f, w, stride, i, off, g), ...);
}
#endif

// Runs the kernels over [lo, hi): `scalar(i)` for particles of class 1 (and regular ones that
// fill no vector), `block(b, first)` for kLanes consecutive regular particles from b of which
// lanes [first, kLanes) are new (a run's last, overlapping vector recomputes lanes the previous
// one did: `block` writes only the new ones' results and counts only their breaks). Returns the
// sum of what they return.
template <class Scalar, class IsBlock, class Block>
std::int64_t sweep_range(std::size_t lo, std::size_t hi, const std::uint8_t* cls, Scalar& scalar,
                         [[maybe_unused]] IsBlock& is_block, [[maybe_unused]] Block& block) {
    std::int64_t total = 0;
    std::size_t i = lo;
    while (i < hi) {
        if (cls[i] != 2) {
            if (cls[i] != 0) total += scalar(i);
            ++i;
            continue;
        }
        std::size_t e = i;
        while (e < hi && cls[e] == 2) ++e;
#ifdef DLSM_SC_LANES
        if (e - i >= std::size_t(kLanes)) {
            auto one = [&](std::size_t b, int first) {
                if (is_block(b)) {
                    total += block(b, first);
                } else {
                    for (int l = first; l < kLanes; ++l) total += scalar(b + std::size_t(l));
                }
            };
            std::size_t b = i;
            for (; b + std::size_t(kLanes) <= e; b += std::size_t(kLanes)) one(b, 0);
            if (b < e) one(e - std::size_t(kLanes), int(std::size_t(kLanes) - (e - b)));
            i = e;
            continue;
        }
#endif
        for (; i < e; ++i) total += scalar(i);
    }
    return total;
}

// Runs the kernels over every owned particle, each exactly once, split among the threads in
// contiguous shares (each writes only its own particles; the split changes no result).
// (Tiles of rows swept along z, to keep the partner planes in cache, were tried: no measurable
// gain at 1,000,000 particles.)
template <class Scalar, class IsBlock, class Block>
std::int64_t sweep(std::size_t n, bool threaded, const std::uint8_t* cls, Scalar scalar,
                   IsBlock is_block, Block block) {
    std::int64_t total = 0;
#pragma omp parallel reduction(+ : total) if (threaded)
    {
#ifdef _OPENMP
        const std::size_t t = std::size_t(omp_get_thread_num());
        const std::size_t nt = std::size_t(omp_get_num_threads());
#else
        const std::size_t t = 0, nt = 1;
#endif
        total += sweep_range(n * t / nt, n * (t + 1) / nt, cls, scalar, is_block, block);
    }
    return total;
}

} // namespace

void set_structured_kernels(bool on) { g_structured = on; }

void Simulation::sc_setup() {
    sc_on_ = false;
    sc_cls_.clear();
    sc_mask_.clear();
    if (config_.lattice.type != LatticeType::SC18) return;
    // Canonical geometry d = a·s, n = d/|d|, with the operations the table uses.
    const double a = spacing_;
    for (int k = 0; k < 18; ++k) {
        const Vec3 d{double(kDir[k][0]) * a, double(kDir[k][1]) * a, double(kDir[k][2]) * a};
        sc_geom_[std::size_t(k)] = {d, (1.0 / norm(d)) * d};
    }
    // Snap the distinct bond vectors that are lattice vectors up to rounding to the canonical
    // ones: exact zeros where the lattice has them, the same vector in both copies of a bond.
    const double tol = 1e-6 * a;
    std::vector<std::int8_t> dir_of(b_.d.table.size(), -1);
    for (std::size_t e = 0; e < b_.d.table.size(); ++e) {
        const Vec3 d = b_.d.table[e].d;
        for (int k = 0; k < 18; ++k) {
            const Vec3& c = sc_geom_[std::size_t(k)].d;
            if (std::fabs(d[0] - c[0]) <= tol && std::fabs(d[1] - c[1]) <= tol &&
                std::fabs(d[2] - c[2]) <= tol) {
                b_.d.table[e] = sc_geom_[std::size_t(k)];
                dir_of[e] = std::int8_t(k);
                break;
            }
        }
    }
    if (!g_structured || any_softening_ || any_shear_law_) return;
    const std::size_t n = p_.n_owned;
    sc_cls_.assign(n, 0);
    sc_mask_.assign(n, 0);
    std::size_t structured = 0;
    for (std::size_t i = 0; i < n; ++i) {
        const std::uint32_t o = b_.offset[i], end = b_.offset[i + 1];
        if (end == o) continue;
        bool ok = true;
        int last = -1;
        std::uint32_t mask = 0;
        for (std::uint32_t k = o; k < end && ok; ++k) {
            const int dir = dir_of[b_.d.index[k]];
            ok = dir > last && b_.type[k] == b_.type[o];
            last = dir;
            if (ok) mask |= 1u << dir;
        }
        if (ok) {
            sc_cls_[i] = 1;
            sc_mask_[i] = mask;
            ++structured;
        }
    }
    sc_on_ = structured > 0;
    if (!sc_on_) {
        sc_cls_.clear();
        sc_mask_.clear();
        return;
    }
    // The local offsets of the 18 partners of an interior particle: from the first particle
    // with all 18 bonds whose partners are all owned (lattice order x fastest:
    // i + s_x + n_x (s_y + n_y s_z) in the rank's block).
    sc_regular_ = false;
    for (std::size_t i = 0; i < n && !sc_regular_; ++i) {
        if (sc_cls_[i] == 0 || sc_mask_[i] != kAllBonds) continue;
        const std::uint32_t o = b_.offset[i];
        bool owned = true;
        for (std::uint32_t k = 0; k < 18; ++k) owned = owned && std::size_t(b_.partner[o + k]) < n;
        if (!owned) continue;
        for (std::uint32_t k = 0; k < 18; ++k) {
            sc_off_[k] = std::int64_t(b_.partner[o + k]) - std::int64_t(i);
        }
        sc_regular_ = true;
    }
    // (class 2 is assigned by sc_classify once bond states and least-squares sets exist)
}

// Class 2 (regular) for the class-1 particles with all 18 bonds intact, a valid least-squares
// inverse, partners at the offsets sc_off_ and a law the vector kernel evaluates (elastic or
// brittle); the others stay class 1. Called at set-up and after bond states were restored;
// commit_breaks demotes 2 → 1 as bonds break.
void Simulation::sc_classify() {
    if (!sc_on_) return;
    const std::size_t n = p_.n_owned;
    for (std::size_t i = 0; i < n; ++i) {
        if (sc_cls_[i] == 0) continue;
        sc_cls_[i] = 1;
        if (!sc_regular_ || !p_.lsq_ok(i) || sc_mask_[i] != kAllBonds) continue;
        const std::uint32_t o = b_.offset[i];
        const DamageEvaluator& law = b_.params[b_.type[o]].normal;
        if (law.can_break() && !law.brittle()) continue;
        bool regular = true;
        for (std::uint32_t k = 0; k < 18 && regular; ++k) {
            regular = b_.state[o + k] == kIntact &&
                      std::int64_t(b_.partner[o + k]) == std::int64_t(i) + sc_off_[k];
        }
        if (regular) sc_cls_[i] = 2;
    }
}

std::size_t Simulation::structured_particles(int cls) const {
    std::size_t count = 0;
    for (std::uint8_t f : sc_cls_) count += cls < 0 ? f != 0 : f == cls;
    return count;
}

void Simulation::sc_strain_pass() {
    const std::size_t n = p_.n_owned;
    const std::uint32_t* const offset = b_.offset.data();
    const std::int32_t* const partner = b_.partner.data();
    const std::uint8_t* const state = b_.state.data();
    const std::uint8_t* const cls = sc_cls_.data();
    const std::uint32_t* const mask = sc_mask_.data();
    const BondGeometry* const g = sc_geom_.data();
    const double* const u = p_.u.data()->data();
    auto scalar = [&](std::size_t i) -> std::int64_t {
        if (!p_.lsq_ok(i)) {
            p_.strain[i] = Sym6{};
            return 0;
        }
        StrainAcc acc;
        strain_all(acc, mask[i], offset[i], u, u + 3 * i, partner, state, g,
                   std::make_index_sequence<18>{});
        Mat3 bmat;
        for (int k = 0; k < 9; ++k) bmat[std::size_t(k)] = acc.b[k];
        p_.strain[i] = sym_product(bmat, p_.a_inv(i));
        return 0;
    };
#ifdef DLSM_SC_LANES
    const std::int64_t* const off = sc_off_.data();
    double* const strain = p_.strain.data()->data();
    const std::uint32_t* const lsq = p_.lsq.data();
    auto is_block = [&](std::size_t i) { return same_lsq(lsq, i); };
    auto block = [&](std::size_t i, int first) -> std::int64_t {
        vd ui[3];
        load3(u + 3 * i, ui);
        vd b[9];
        for (auto& x : b) x = vzero();
        vstrain_all(b, u, ui, i, off, g, std::make_index_sequence<18>{});
        vd ai[6], e[6];
        const Sym6& a = p_.a_inv(i);
        for (int c = 0; c < 6; ++c) ai[c] = broadcast(a[std::size_t(c)]);
        sym_product_v(b, ai, e);
        for (int c = 0; c < 6; ++c) store_lanes<6>(strain + 6 * i, c, e[c], first);
        return 0;
    };
#else
    auto is_block = [](std::size_t) { return false; };
    auto block = [](std::size_t, int) -> std::int64_t { return 0; };
#endif
    sweep(n, threaded_, cls, scalar, is_block, block);
}

template <bool kShear>
std::int64_t Simulation::sc_bond_pass(bool linear, bool record) {
    const std::size_t n = p_.n_owned;
    const std::uint32_t* const offset = b_.offset.data();
    const std::int32_t* const partner = b_.partner.data();
    std::uint8_t* const state = b_.state.data();
    const std::uint8_t* const cls = sc_cls_.data();
    const std::uint32_t* const mask = sc_mask_.data();
    const std::uint16_t* const type = b_.type.data();
    const BondGeometry* const g = sc_geom_.data();
    const double* const u = p_.u.data()->data();
    const double* const strain = kShear ? p_.strain.data()->data() : nullptr;
    const bool energy_form = config_.solver.shear == ShearForm::Energy;
    const bool contacts = config_.solver.contacts && !linear;
    auto consts = [&](std::size_t i) {
        const BondParams& bp = b_.params[type[offset[i]]];
        BondConsts c;
        c.kn = bp.kn;
        c.ks = bp.ks;
        c.law = &bp.normal;
        c.can_break = !linear && bp.normal.can_break();
        c.contacts = contacts;
        c.energy_form = energy_form;
        c.record = record;
        return c;
    };
    auto scalar = [&](std::size_t i) -> std::int64_t {
        const BondConsts c = consts(i);
        BondAcc acc;
        bond_all<kShear>(acc, c, mask[i], offset[i], u, u + 3 * i, strain,
                         kShear ? strain + 6 * i : nullptr, partner, state, g,
                         std::make_index_sequence<18>{});
        p_.f[i] = {acc.f[0], acc.f[1], acc.f[2]};
        if (record) p_.energy[i] = acc.energy;
        if constexpr (kShear) {
            if (energy_form) {
                const Sym6 tau{acc.tau[0], acc.tau[1], acc.tau[2], acc.tau[3], acc.tau[4], acc.tau[5]};
                p_.shear_w.set(i, p_.lsq_ok(i) ? product(tau, p_.a_inv(i)) : Mat3{});
            }
        }
        return acc.broke;
    };
#ifdef DLSM_SC_LANES
    const std::int64_t* const off = sc_off_.data();
    double* const f = p_.f.data()->data();
    double* const w = p_.uses_shear_w ? p_.shear_w.data.data() : nullptr;
    const std::size_t stride = p_.shear_w.stride;
    const std::uint32_t* const lsq = p_.lsq.data();
    // Lanes share one bond material (its constants are scalars) and one A⁻¹.
    auto is_block = [&](std::size_t i) {
        if (!same_lsq(lsq, i)) return false;
        const std::uint16_t t0 = type[offset[i]];
        for (int l = 1; l < kLanes; ++l) {
            if (type[offset[i + std::size_t(l)]] != t0) return false;
        }
        return true;
    };
    auto block = [&](std::size_t i, int first) -> std::int64_t {
        const BondConsts c = consts(i);
        const double inv_u = c.law->inv_u_ult();
        vd ui[3];
        load3(u + 3 * i, ui);
        vd ei[6] = {vzero(), vzero(), vzero(), vzero(), vzero(), vzero()};
        if constexpr (kShear) load6(strain + 6 * i, ei);
        VBondAcc acc;
        vbond_all<kShear>(acc, c, inv_u, u, strain, ui, ei, i, off, g, std::make_index_sequence<18>{});
        for (int r = 0; r < 3; ++r) store_lanes<3>(f + 3 * i, r, acc.f[r], first);
        if (record) store_lanes<1>(p_.energy.data() + i, 0, acc.energy, first);
        if constexpr (kShear) {
            if (energy_form) {
                // (lanes before `first` get the values the previous vector gave them)
                vd ai[6], wv[9];
                const Sym6& a = p_.a_inv(i);
                for (int k = 0; k < 6; ++k) ai[k] = broadcast(a[std::size_t(k)]);
                product_v(acc.tau, ai, wv);
                for (int k = 0; k < 9; ++k) store_vd(w + std::size_t(k) * stride + i, wv[k]);
            }
        }
        std::int64_t broke = 0;
        for (int l = first; l < kLanes; ++l) {
            const auto bits = static_cast<std::uint64_t>(acc.brk[l]);
            if (bits == 0) continue;
            for (std::uint32_t k = 0; k < 18; ++k) {
                if ((bits >> k) & 1u) {
                    state[offset[i + std::size_t(l)] + k] = kBrokenNow;
                    ++broke;
                }
            }
        }
        return broke;
    };
#else
    auto is_block = [](std::size_t) { return false; };
    auto block = [](std::size_t, int) -> std::int64_t { return 0; };
#endif
    return sweep(n, threaded_, cls, scalar, is_block, block);
}

template std::int64_t Simulation::sc_bond_pass<true>(bool, bool);
template std::int64_t Simulation::sc_bond_pass<false>(bool, bool);

void Simulation::sc_shear_pass() {
    const std::size_t n = p_.n_owned;
    const std::uint32_t* const offset = b_.offset.data();
    const std::int32_t* const partner = b_.partner.data();
    const std::uint8_t* const state = b_.state.data();
    const std::uint8_t* const cls = sc_cls_.data();
    const std::uint32_t* const mask = sc_mask_.data();
    const BondGeometry* const g = sc_geom_.data();
    const double* const w = p_.shear_w.data.data();
    const std::size_t stride = p_.shear_w.stride;
    auto scalar = [&](std::size_t i) -> std::int64_t {
        ShearAcc acc;
        shear_all(acc, mask[i], offset[i], w, stride, partner, state, g, std::make_index_sequence<18>{});
        const Vec3 sum_d{acc.sum_d[0], acc.sum_d[1], acc.sum_d[2]};
        Vec3 force{acc.f[0], acc.f[1], acc.f[2]};
        force += mul(p_.shear_w.get(i), sum_d);
        p_.f[i] += force;
        return 0;
    };
#ifdef DLSM_SC_LANES
    const std::int64_t* const off = sc_off_.data();
    double* const f = p_.f.data()->data();
    // Σ d over the 18 intact bonds, added in canonical order as the scalar kernel adds it.
    double sum_d[3] = {0, 0, 0};
    for (int k = 0; k < 18; ++k) {
        for (int c = 0; c < 3; ++c) {
            if (kDir[k][c] != 0) sum_d[c] += sc_geom_[std::size_t(k)].d[std::size_t(c)];
        }
    }
    auto is_block = [](std::size_t) { return true; };
    auto block = [&](std::size_t i, int first) -> std::int64_t {
        vd fv[3] = {vzero(), vzero(), vzero()};
        vshear_all(fv, w, stride, i, off, g, std::make_index_sequence<18>{});
        vd fi[3];
        load3(f + 3 * i, fi);
        for (int r = 0; r < 3; ++r) {
            // force_r + (W_i Σd)_r (mul() of math.hpp: all three terms), then f_r += force_r
            const vd wi_sd = load_vd(w + std::size_t(3 * r + 0) * stride + i) * sum_d[0] +
                             load_vd(w + std::size_t(3 * r + 1) * stride + i) * sum_d[1] +
                             load_vd(w + std::size_t(3 * r + 2) * stride + i) * sum_d[2];
            store_lanes<3>(f + 3 * i, r, fi[r] + (fv[r] + wi_sd), first);
        }
        return 0;
    };
#else
    auto is_block = [](std::size_t) { return false; };
    auto block = [](std::size_t, int) -> std::int64_t { return 0; };
#endif
    sweep(n, threaded_, cls, scalar, is_block, block);
}

} // namespace dlsm::physics
