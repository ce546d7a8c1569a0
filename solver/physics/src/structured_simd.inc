// The vector kernels of the SC-18 structured passes (structured_simd.hpp), written once for any
// lane count. Included by structured_simd_<isa>.cpp, which defines
//   DLSM_SC_LANES  lanes per vector (8: AVX-512, 4: AVX2, 2: the default SSE2 / NEON)
//   DLSM_SC_ENTRY  the name of its entry function (simd_avx512, ...)
// and is compiled with that instruction set's flags. Each lane does the operations of the
// scalar kernel of structured.cpp in its order; a skipped term of the scalar kernel is an added
// +0 here (see structured.cpp's contract), so every lane count gives the same bits.
#include <cstring>
#include <utility>

#include "structured_common.hpp"
#include "structured_simd.hpp"

namespace dlsm::physics::sc {
namespace {

constexpr int L = DLSM_SC_LANES;
typedef double vd __attribute__((vector_size(8 * L)));
typedef long long vm __attribute__((vector_size(8 * L))); // comparison masks: −1 or 0

DLSM_INLINE vd vzero() {
    return vd{};
}
DLSM_INLINE vd broadcast(double x) {
    vd v;
    for (int l = 0; l < L; ++l)
        v[l] = x;
    return v;
}
DLSM_INLINE vd load_vd(const double* p) {
    vd v;
    std::memcpy(&v, p, sizeof v);
    return v;
}
DLSM_INLINE void store_vd(double* p, vd v) {
    std::memcpy(p, &v, sizeof v);
}

// Transposed loads of L consecutive records of S = 3 or 6 doubles (S contiguous vector loads)
// into one vector per component, by constant two-input shuffles.
struct Mask {
    long long v[kMaxLanes];
};
// Step 1 of component c over records [0, R) (R = L for S = 3, L/2 per half for S = 6): the
// lanes found in the first two vectors; step 2: those in the third.
constexpr Mask step_mask(int s, int c, int step) {
    Mask m{};
    const int records = s == 3 ? L : L / 2;
    for (int l = 0; l < L; ++l) {
        if (l >= records)
            continue;
        const int pos = s * l + c, q = pos / L, e = pos % L;
        if (step == 1)
            m.v[l] = q == 0 ? e : (q == 1 ? L + e : 0);
        else
            m.v[l] = q == 2 ? L + e : l;
    }
    return m;
}
// The first L/2 lanes of the first input, then the first L/2 of the second.
constexpr Mask halves_mask() {
    Mask m{};
    for (int l = 0; l < L; ++l)
        m.v[l] = l < L / 2 ? l : L + (l - L / 2);
    return m;
}
template <Mask A, std::size_t... I> DLSM_INLINE vm to_vm(std::index_sequence<I...>) {
    return vm{A.v[I]...};
}
template <Mask A> DLSM_INLINE vm mask_of() {
    return to_vm<A>(std::make_index_sequence<L>{});
}
template <int S, int C> DLSM_INLINE vd transposed(const vd* v) {
    const vm m1 = mask_of<step_mask(S, C, 1)>();
    const vm m2 = mask_of<step_mask(S, C, 2)>();
    if constexpr (S == 3) {
        return __builtin_shuffle(__builtin_shuffle(v[0], v[1], m1), v[2], m2);
    } else {
        const vd lo = __builtin_shuffle(__builtin_shuffle(v[0], v[1], m1), v[2], m2);
        const vd hi = __builtin_shuffle(__builtin_shuffle(v[3], v[4], m1), v[5], m2);
        return __builtin_shuffle(lo, hi, mask_of<halves_mask()>());
    }
}
// x[c] = component c of the Vec3 records p[0 .. 3·L).
DLSM_INLINE void load3(const double* p, vd (&x)[3]) {
    const vd v[3] = {load_vd(p), load_vd(p + L), load_vd(p + 2 * L)};
    x[0] = transposed<3, 0>(v);
    x[1] = transposed<3, 1>(v);
    x[2] = transposed<3, 2>(v);
}
// x[c] = component c of the Sym6 records p[0 .. 6·L).
DLSM_INLINE void load6(const double* p, vd (&x)[6]) {
    const vd v[6] = {load_vd(p),         load_vd(p + L),     load_vd(p + 2 * L),
                     load_vd(p + 3 * L), load_vd(p + 4 * L), load_vd(p + 5 * L)};
    x[0] = transposed<6, 0>(v);
    x[1] = transposed<6, 1>(v);
    x[2] = transposed<6, 2>(v);
    x[3] = transposed<6, 3>(v);
    x[4] = transposed<6, 4>(v);
    x[5] = transposed<6, 5>(v);
}
// Component c of the lanes in `write` (bit l: lane l) into records of S doubles at p.
constexpr unsigned kAllLanes = (1u << L) - 1u;
template <int S> DLSM_INLINE void store_lanes(double* p, int c, vd v, unsigned write) {
    for (int l = 0; l < L; ++l) {
        if ((write >> l) & 1u)
            p[l * S + c] = v[l];
    }
}
// S component k of the lanes in `write` (component-major: one vector store for all lanes).
DLSM_INLINE void store_w(const SimdView& v, int k, std::size_t i, vd w, unsigned write) {
    double* p = v.w + std::size_t(k) * v.w_stride + i;
    if (write == kAllLanes) {
        store_vd(p, w);
        return;
    }
    for (int l = 0; l < L; ++l) {
        if ((write >> l) & 1u)
            p[l] = w[l];
    }
}
// W = wv (row-major) as S = ½(W + Wᵀ) into the S columns and, with `skew`, K = ½(W − Wᵀ) into
// skew[c · kMaxLanes + l] (sym_part and skew_part of math.hpp, lane by lane).
DLSM_INLINE void store_w_parts(const SimdView& v, std::size_t i, const vd (&wv)[9], unsigned write,
                               double* skew) {
    store_w(v, 0, i, wv[0], write);
    store_w(v, 1, i, wv[4], write);
    store_w(v, 2, i, wv[8], write);
    store_w(v, 3, i, 0.5 * (wv[5] + wv[7]), write);
    store_w(v, 4, i, 0.5 * (wv[2] + wv[6]), write);
    store_w(v, 5, i, 0.5 * (wv[1] + wv[3]), write);
    if (skew == nullptr)
        return;
    const vd k[3] = {0.5 * (wv[5] - wv[7]), 0.5 * (wv[2] - wv[6]), 0.5 * (wv[1] - wv[3])};
    for (int c = 0; c < 3; ++c) {
        for (int l = 0; l < L; ++l) {
            if ((write >> l) & 1u)
                skew[c * kMaxLanes + l] = k[c][l];
        }
    }
}
// Output vector q of the records (S doubles each) of L lanes, built from the component vectors
// x[0 .. S) (the inverse of transposed()): element e is component (qL + e) % S of lane
// (qL + e) / S. First x[0] and x[1], then component c into the lanes built so far.
constexpr Mask record_first_mask(int s, int q) {
    Mask m{};
    for (int e = 0; e < L; ++e) {
        const int pos = q * L + e, c = pos % s;
        m.v[e] = c == 0 ? pos / s : (c == 1 ? L + pos / s : 0);
    }
    return m;
}
constexpr Mask record_mask(int s, int q, int c) {
    Mask m{};
    for (int e = 0; e < L; ++e) {
        const int pos = q * L + e;
        m.v[e] = pos % s == c ? L + pos / s : e;
    }
    return m;
}
template <int S, int Q, int... C>
DLSM_INLINE vd record_vector(const vd* x, std::integer_sequence<int, C...>) {
    vd out = __builtin_shuffle(x[0], x[1], mask_of<record_first_mask(S, Q)>());
    ((out = __builtin_shuffle(out, x[C + 2], mask_of<record_mask(S, Q, C + 2)>())), ...);
    return out;
}
// The records p[0 .. S·L) from the component vectors x[0 .. S) of the lanes in `write`: all
// lanes by S shuffled vector stores, else lane by lane (store_lanes).
template <int S, int... Q>
DLSM_INLINE void store_all_records(double* p, const vd* x, std::integer_sequence<int, Q...>) {
    (store_vd(p + Q * L, record_vector<S, Q>(x, std::make_integer_sequence<int, S - 2>{})), ...);
}
template <int S> DLSM_INLINE void store_records(double* p, const vd* x, unsigned write) {
    if (write == kAllLanes) {
        store_all_records<S>(p, x, std::make_integer_sequence<int, S>{});
        return;
    }
    for (int c = 0; c < S; ++c)
        store_lanes<S>(p, c, x[c], write);
}
DLSM_INLINE void store_breaks(std::uint32_t* brk, vm b, unsigned write) {
    if (write == kAllLanes) {
        typedef std::uint32_t vu __attribute__((vector_size(4 * L)));
        const vu narrow = __builtin_convertvector(b, vu); // (the masks fit in 18 bits)
        std::memcpy(brk, &narrow, sizeof narrow);
        return;
    }
    for (int l = 0; l < L; ++l) {
        if ((write >> l) & 1u)
            brk[l] = std::uint32_t(static_cast<unsigned long long>(b[l]));
    }
}

// Masked blocks (class 4, structured.cpp): the lanes' bond masks (bit K: bond K present) and
// whether lane l has bond K. An absent bond adds +0 where the scalar kernel skips it.
DLSM_INLINE vm load_masks(const std::uint32_t* m) {
    vm r;
    for (int l = 0; l < L; ++l)
        r[l] = static_cast<long long>(m[l]);
    return r;
}
template <int K> DLSM_INLINE vm present(vm masks) {
    return vm((masks & (1LL << K)) != 0);
}
// The lanes' A⁻¹ (6 Voigt components): the block's one entry, or each lane's (a == nullptr).
DLSM_INLINE void load_a_inv(const SimdView& v, const double* a, std::size_t i, vd (&ai)[6]) {
    if (a != nullptr) {
        for (int c = 0; c < 6; ++c)
            ai[c] = broadcast(a[c]);
        return;
    }
    for (int l = 0; l < L; ++l) {
        const double* e = v.a_inv_table + 6 * std::size_t(v.lsq[i + std::size_t(l)]);
        for (int c = 0; c < 6; ++c)
            ai[c][l] = e[c];
    }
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

// ---- strain pass: B = Σ Δu ⊗ d ----
template <int K, bool kMasked>
DLSM_INLINE void vstrain_bond(vd (&b)[9], const SimdView& v, const vd (&ui)[3], std::size_t i,
                              vm masks) {
    constexpr unsigned M = kMask<K>;
    vd uj[3];
    load3(v.u + 3 * std::size_t(std::int64_t(i) + v.off[K]), uj);
    vd du[3] = {uj[0] - ui[0], uj[1] - ui[1], uj[2] - ui[2]};
    if constexpr (kMasked) {
        const vm p = present<K>(masks);
        for (auto& x : du)
            x = p ? x : vzero();
    }
    add_outer_m<M>(b, du, v.d + 3 * K);
}
template <bool kMasked, std::size_t... K>
DLSM_INLINE void vstrain_all(vd (&b)[9], const SimdView& v, const vd (&ui)[3], std::size_t i,
                             vm masks, std::index_sequence<K...>) {
    (vstrain_bond<int(K), kMasked>(b, v, ui, i, masks), ...);
}

template <bool kMasked>
void strain_block_t(const SimdView& v, const double* a_inv, std::size_t i, unsigned write) {
    vd ui[3];
    load3(v.u + 3 * i, ui);
    vd b[9];
    for (auto& x : b)
        x = vzero();
    const vm masks = kMasked ? load_masks(v.live + i) : vm{}; // (a broken bond: as absent)
    vstrain_all<kMasked>(b, v, ui, i, masks, std::make_index_sequence<18>{});
    vd ai[6], e[6];
    load_a_inv(v, a_inv, i, ai);
    sym_product_v(b, ai, e);
    store_records<6>(v.strain_out + 6 * i, e, write);
}

void strain_block(const SimdView& v, const double* a_inv, std::size_t i, unsigned write,
                  bool masked) {
    if (masked)
        strain_block_t<true>(v, a_inv, i, write);
    else
        strain_block_t<false>(v, a_inv, i, write);
}

// ---- bond pass ----
struct VBondAcc {
    vd f[3] = {vzero(), vzero(), vzero()};
    vd tau[6] = {vzero(), vzero(), vzero(), vzero(), vzero(), vzero()};
    vd energy = vzero(); // J (record only)
    vm brk = vm{};       // bit K: bond K broke this step
};

template <int K, bool kShear, bool kMasked>
DLSM_INLINE void vbond_bond(VBondAcc& acc, const SimdBond& c, const SimdView& v, const vd (&ui)[3],
                            const vd (&ei)[6], std::size_t i, vm masks, vm lives) {
    constexpr unsigned M = kMask<K>;
    const std::size_t j0 = std::size_t(std::int64_t(i) + v.off[K]);
    const double* d = v.d + 3 * K;
    const double* nrm = v.n + 3 * K;
    vd uj[3];
    load3(v.u + 3 * j0, uj);
    vd du[3];
    delta_m<M>(du, uj, ui, vzero());
    const vd un = dotm<M>(du, nrm);
    vd us[3] = {vzero(), vzero(), vzero()};
    if constexpr (kShear) {
        vd ej[6];
        load6(v.strain + 6 * j0, ej);
        shear_deformation<M>(
            us, ei, [&](int k) { return ej[k]; }, d, nrm, vzero());
    }
    // Brittle: damage(u_n) = 1 exactly when u_n > 0 and u_n · (1/u*) ≥ 1 (damage_law.hpp).
    vm brk = c.can_break ? vm((un > 0.0) & (un * c.inv_u >= 1.0)) : vm{};
    vm drop = brk; // lanes whose bond K adds nothing: broke now (or absent, or broken)
    vm contact{};  // lanes whose broken bond K is a contact in compression
    if constexpr (kMasked) {
        const vm live = present<K>(lives);
        brk &= live;
        drop = brk | ~live;
        if (c.contacts)
            contact = present<K>(masks) & ~live & vm(un < 0.0);
    }
    acc.brk |= brk & (1LL << K);
    const vd z = vzero();
    auto keep = [&](vd x) { return drop ? z : x; };
    const vd fn = c.kn * un;
    if (c.record)
        acc.energy += keep(bond_energy<kShear>(fn, un, c.ks, us));
    // A contact's f_n n and ½ · ½ f_n u_n (the scalar kernel's broken-bond branch); its lanes
    // added +0 above, so each lane adds one non-zero term per bond, in the scalar kernel's order.
    auto add_contact = [&] {
        if constexpr (kMasked) {
            if (!c.contacts)
                return;
            if (c.record)
                acc.energy += contact ? 0.5 * 0.5 * fn * un : z;
            if constexpr (has<M, 0>())
                acc.f[0] += contact ? fn * nrm[0] : z;
            if constexpr (has<M, 1>())
                acc.f[1] += contact ? fn * nrm[1] : z;
            if constexpr (has<M, 2>())
                acc.f[2] += contact ? fn * nrm[2] : z;
        }
    };
    if (kShear && !c.energy_form) {
        for (int r = 0; r < 3; ++r) {
            const vd fk = ((M >> r) & 1u) ? fn * nrm[r] : z;
            acc.f[r] += keep(fk + c.ks * us[r]);
        }
        add_contact();
        return;
    }
    if constexpr (has<M, 0>())
        acc.f[0] += keep(fn * nrm[0]);
    if constexpr (has<M, 1>())
        acc.f[1] += keep(fn * nrm[1]);
    if constexpr (has<M, 2>())
        acc.f[2] += keep(fn * nrm[2]);
    add_contact();
    if constexpr (kShear)
        add_tau<M>(acc.tau, 0.5 * c.ks, us, d, keep);
}
template <bool kShear, bool kMasked, std::size_t... K>
DLSM_INLINE void vbond_all(VBondAcc& acc, const SimdBond& c, const SimdView& v, const vd (&ui)[3],
                           const vd (&ei)[6], std::size_t i, vm masks, vm lives,
                           std::index_sequence<K...>) {
    (vbond_bond<int(K), kShear, kMasked>(acc, c, v, ui, ei, i, masks, lives), ...);
}

template <bool kShear, bool kMasked>
void bond_block_t(const SimdView& v, const SimdBond& c, const double* a_inv, std::size_t i,
                  unsigned write, std::uint32_t* brk, double* energy, double* skew) {
    (void)skew; // (energy form only)
    vd ui[3];
    load3(v.u + 3 * i, ui);
    vd ei[6] = {vzero(), vzero(), vzero(), vzero(), vzero(), vzero()};
    if constexpr (kShear)
        load6(v.strain + 6 * i, ei);
    const vm masks = kMasked ? load_masks(v.mask + i) : vm{};
    const vm lives = kMasked ? load_masks(v.live + i) : vm{};
    VBondAcc acc;
    vbond_all<kShear, kMasked>(acc, c, v, ui, ei, i, masks, lives, std::make_index_sequence<18>{});
    store_records<3>(v.f + 3 * i, acc.f, write);
    if (c.record)
        store_lanes<1>(energy, 0, acc.energy, write);
    if constexpr (kShear) {
        if (c.energy_form) {
            vd ai[6], wv[9];
            load_a_inv(v, a_inv, i, ai);
            product_v(acc.tau, ai, wv);
            store_w_parts(v, i, wv, write, skew);
        }
    }
    store_breaks(brk, acc.brk, write);
}

template <bool kShear>
void bond_block(const SimdView& v, const SimdBond& c, const double* a_inv, std::size_t i,
                unsigned write, std::uint32_t* brk, double* energy, double* skew, bool masked) {
    if (masked)
        bond_block_t<kShear, true>(v, c, a_inv, i, write, brk, energy, skew);
    else
        bond_block_t<kShear, false>(v, c, a_inv, i, write, brk, energy, skew);
}

// ---- bond pass, regular form (energy shear form; structured.cpp, "Regular form") ----
struct VRegularAcc {
    vd f[3] = {vzero(), vzero(), vzero()};
    vd s[6];             // L_own(ε_i) + Σ L_K(ε_j)
    vd energy = vzero(); // J (record only)
    vm brk = vm{};       // bit K: bond K breaks this step (the lane is redone by the caller)
};

template <int K, bool kRecord>
DLSM_INLINE void vregular_bond(VRegularAcc& acc, const SimdBond& c, const SimdView& v,
                               const vd (&ui)[3], const vd (&ei)[6], std::size_t i) {
    constexpr unsigned M = kMask<K>;
    const std::size_t j0 = std::size_t(std::int64_t(i) + v.off[K]);
    const double* nrm = v.n + 3 * K;
    vd uj[3];
    load3(v.u + 3 * j0, uj);
    vd du[3];
    delta_m<M>(du, uj, ui, vzero());
    const vd un = dotm<M>(du, nrm);
    vd ej[6];
    load6(v.strain + 6 * j0, ej);
    if (c.can_break)
        acc.brk |= vm((un > 0.0) & (un * c.inv_u >= 1.0)) & (1LL << K);
    const vd fn = c.kn * un;
    if constexpr (kRecord) {
        vd us[3];
        shear_deformation<M>(
            us, ei, [&](int k) { return ej[k]; }, v.d + 3 * K, nrm, vzero());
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
template <bool kRecord, std::size_t... K>
DLSM_INLINE void vregular_all(VRegularAcc& acc, const SimdBond& c, const SimdView& v,
                              const vd (&ui)[3], const vd (&ei)[6], std::size_t i,
                              std::index_sequence<K...>) {
    (vregular_bond<int(K), kRecord>(acc, c, v, ui, ei, i), ...);
}

// (the recording step separately: its energy needs every component of ε_j)
template <bool kRecord>
void bond_regular_block_t(const SimdView& v, const SimdBond& c, const double* a_inv, std::size_t i,
                          unsigned write, std::uint32_t* brk, double* energy) {
    vd ui[3];
    load3(v.u + 3 * i, ui);
    vd ei[6];
    load6(v.strain + 6 * i, ei);
    VRegularAcc acc;
    regular_own(acc.s, ei);
    vregular_all<kRecord>(acc, c, v, ui, ei, i, std::make_index_sequence<18>{});
    store_records<3>(v.f + 3 * i, acc.f, write);
    if constexpr (kRecord)
        store_lanes<1>(energy, 0, acc.energy, write);
    vd tau[6], ai[6], wv[9];
    for (int k = 0; k < 6; ++k)
        tau[k] = c.c_tau * acc.s[k];
    load_a_inv(v, a_inv, i, ai);
    product_v(tau, ai, wv);
    store_w_parts(v, i, wv, write, nullptr); // (regular lanes: A⁻¹ isotropic, K = 0)
    store_breaks(brk, acc.brk, write);
}

void bond_regular_block(const SimdView& v, const SimdBond& c, const double* a_inv, std::size_t i,
                        unsigned write, std::uint32_t* brk, double* energy) {
    if (c.record)
        bond_regular_block_t<true>(v, c, a_inv, i, write, brk, energy);
    else
        bond_regular_block_t<false>(v, c, a_inv, i, write, brk, energy);
}

// ---- shear pass (energy form): F_i += Σ S_j d over the 18 bonds, then + S_i Σd ----
// (the skew parts K of W are added afterwards: Simulation::add_skew_shear)
// (masked: sd accumulates each lane's Σd over its present bonds, as the scalar kernel does)
template <int K, bool kMasked>
DLSM_INLINE void vshear_bond(vd (&f)[3], vd (&sd)[3], const SimdView& v, std::size_t i, vm masks) {
    constexpr unsigned M = kMask<K>;
    const double* wj = v.w + std::size_t(std::int64_t(i) + v.off[K]);
    const double* d = v.d + 3 * K;
    vm p{};
    if constexpr (kMasked)
        p = present<K>(masks);
    for (int r = 0; r < 3; ++r) {
        vd row[3] = {vzero(), vzero(), vzero()};
        if constexpr (has<M, 0>())
            row[0] = load_vd(wj + std::size_t(kVoigtOf[r][0]) * v.w_stride);
        if constexpr (has<M, 1>())
            row[1] = load_vd(wj + std::size_t(kVoigtOf[r][1]) * v.w_stride);
        if constexpr (has<M, 2>())
            row[2] = load_vd(wj + std::size_t(kVoigtOf[r][2]) * v.w_stride);
        const vd t = dotm<M>(row, d);
        if constexpr (kMasked)
            f[r] += p ? t : vzero();
        else
            f[r] += t;
    }
    if constexpr (kMasked) {
        for (int c = 0; c < 3; ++c) {
            if (((M >> c) & 1u) != 0)
                sd[c] += p ? broadcast(d[c]) : vzero();
        }
    }
}
template <bool kMasked, std::size_t... K>
DLSM_INLINE void vshear_all(vd (&f)[3], vd (&sd)[3], const SimdView& v, std::size_t i, vm masks,
                            std::index_sequence<K...>) {
    (vshear_bond<int(K), kMasked>(f, sd, v, i, masks), ...);
}

template <bool kMasked> void shear_block_t(const SimdView& v, std::size_t i, unsigned write) {
    vd fv[3] = {vzero(), vzero(), vzero()};
    vd sd[3] = {vzero(), vzero(), vzero()};
    const vm masks = kMasked ? load_masks(v.live + i) : vm{}; // (a broken bond: as absent)
    vshear_all<kMasked>(fv, sd, v, i, masks, std::make_index_sequence<18>{});
    if constexpr (!kMasked) {
        for (int c = 0; c < 3; ++c)
            sd[c] = broadcast(v.sum_d[c]);
    }
    vd fi[3];
    load3(v.f + 3 * i, fi);
    const double* w = v.w;
    const std::size_t stride = v.w_stride;
    vd fo[3];
    for (int r = 0; r < 3; ++r) {
        // force_r + (S_i Σd)_r (mul() of math.hpp: all three terms), then f_r += force_r
        const vd wi_sd = load_vd(w + std::size_t(kVoigtOf[r][0]) * stride + i) * sd[0] +
                         load_vd(w + std::size_t(kVoigtOf[r][1]) * stride + i) * sd[1] +
                         load_vd(w + std::size_t(kVoigtOf[r][2]) * stride + i) * sd[2];
        fo[r] = fi[r] + (fv[r] + wi_sd);
    }
    store_records<3>(v.f + 3 * i, fo, write);
}

void shear_block(const SimdView& v, std::size_t i, unsigned write, bool masked) {
    if (masked)
        shear_block_t<true>(v, i, write);
    else
        shear_block_t<false>(v, i, write);
}

} // namespace

const SimdKernels* DLSM_SC_ENTRY() {
    static const SimdKernels kernels{
        DLSM_SC_NAME,        L,           &strain_block, &bond_block<true>, &bond_block<false>,
        &bond_regular_block, &shear_block};
    return &kernels;
}

} // namespace dlsm::physics::sc
