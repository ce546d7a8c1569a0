// Internal to structured*.cpp: the SC-18 directions and the per-bond pieces that the scalar
// kernels (T = double, structured.cpp) and the vector kernels (T = a vector of lanes,
// structured_simd.inc, compiled once per instruction set) share, each written once so that
// both do the same operations (the contract at the top of structured.cpp).
//
// Everything here has internal linkage (an unnamed namespace): the translation units that
// include it are compiled for different instruction sets, and a function they shared by
// linkage could reach a CPU without the set it was compiled for.
#pragma once

#include <cstdint>

#define DLSM_INLINE [[gnu::always_inline]] inline

namespace dlsm::physics::sc {
namespace {

// The 18 SC-18 directions in canonical order: lexicographic in (s_z, s_y, s_x), the order of
// the partner ids i + s_x + n_x (s_y + n_y s_z) of a lattice numbered x fastest.
constexpr int kDir[18][3] = {{0, -1, -1}, {-1, 0, -1}, {0, 0, -1}, {1, 0, -1}, {0, 1, -1},
                             {-1, -1, 0}, {0, -1, 0},  {1, -1, 0}, {-1, 0, 0}, {1, 0, 0},
                             {-1, 1, 0},  {0, 1, 0},   {1, 1, 0},  {0, -1, 1}, {-1, 0, 1},
                             {0, 0, 1},   {1, 0, 1},   {0, 1, 1}};
constexpr std::uint32_t kAllBonds = (1u << 18) - 1;

// Bit c set: component c of direction K is non-zero.
template <int K>
constexpr unsigned kMask = (kDir[K][0] != 0 ? 1u : 0u) | (kDir[K][1] != 0 ? 2u : 0u) |
                           (kDir[K][2] != 0 ? 4u : 0u);

template <unsigned M, int C> constexpr bool has() {
    return (M >> C) & 1u;
}

// Σ_c a_c b_c over the components in M, left to right: the 3-term dot() without its exact
// zero terms.
template <unsigned M, class A, class B> DLSM_INLINE auto dotm(const A* a, const B* b) {
    if constexpr (M == 1u)
        return a[0] * b[0];
    else if constexpr (M == 2u)
        return a[1] * b[1];
    else if constexpr (M == 4u)
        return a[2] * b[2];
    else if constexpr (M == 3u)
        return a[0] * b[0] + a[1] * b[1];
    else if constexpr (M == 5u)
        return a[0] * b[0] + a[2] * b[2];
    else if constexpr (M == 6u)
        return a[1] * b[1] + a[2] * b[2];
    else
        return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

// Voigt index of tensor component (r, c) (xx yy zz yz xz xy).
constexpr int kVoigtOf[3][3] = {{0, 5, 4}, {5, 1, 3}, {4, 3, 2}};

// B += Δu ⊗ d (add_outer of math.hpp) without its zero products.
template <unsigned M, class T>
DLSM_INLINE void add_outer_m(T (&b)[9], const T (&du)[3], const double* d) {
    for (int r = 0; r < 3; ++r) {
        if constexpr (has<M, 0>())
            b[3 * r + 0] += du[r] * d[0];
        if constexpr (has<M, 1>())
            b[3 * r + 1] += du[r] * d[1];
        if constexpr (has<M, 2>())
            b[3 * r + 2] += du[r] * d[2];
    }
}

// Δu = u_j − u_i on the components in M (the others stay `zero`: u_n needs only those).
template <unsigned M, class T>
DLSM_INLINE void delta_m(T (&du)[3], const T* uj, const T* ui, T zero) {
    du[0] = du[1] = du[2] = zero;
    if constexpr (has<M, 0>())
        du[0] = uj[0] - ui[0];
    if constexpr (has<M, 1>())
        du[1] = uj[1] - ui[1];
    if constexpr (has<M, 2>())
        du[2] = uj[2] - ui[2];
}

// The bond's share of the strain energy (J, record only): ½ (½ f_n u_n + ½ k_s |û_s|²), the
// shear term only with kShear.
template <bool kShear, class T> DLSM_INLINE T bond_energy(T fn, T un, double ks, const T (&us)[3]) {
    if constexpr (kShear)
        return 0.5 * (0.5 * fn * un + 0.5 * ks * (us[0] * us[0] + us[1] * us[1] + us[2] * us[2]));
    else
        return 0.5 * (0.5 * fn * un);
}

// Shear deformation (eq. 6): w = ½ ((ε_i + ε_j) d) with ε_b = ½(ε_i + ε_j), û_s = w − (w·n) n,
// from the Voigt components of ε_i and ε_j (ej(c): component c of the partner's).
template <unsigned M, class T, class Ej>
DLSM_INLINE void shear_deformation(T (&us)[3], const T* ei, Ej ej, const double* d,
                                   const double* nrm, T zero) {
    T w[3];
    for (int r = 0; r < 3; ++r) {
        T e[3] = {zero, zero, zero};
        if constexpr (has<M, 0>())
            e[0] = ei[kVoigtOf[r][0]] + ej(kVoigtOf[r][0]);
        if constexpr (has<M, 1>())
            e[1] = ei[kVoigtOf[r][1]] + ej(kVoigtOf[r][1]);
        if constexpr (has<M, 2>())
            e[2] = ei[kVoigtOf[r][2]] + ej(kVoigtOf[r][2]);
        w[r] = 0.5 * dotm<M>(e, d);
    }
    const T t = dotm<M>(w, nrm);
    for (int r = 0; r < 3; ++r)
        us[r] = w[r];
    if constexpr (has<M, 0>())
        us[0] = w[0] - t * nrm[0];
    if constexpr (has<M, 1>())
        us[1] = w[1] - t * nrm[1];
    if constexpr (has<M, 2>())
        us[2] = w[2] - t * nrm[2];
}

// add_sym_outer(τ, s, û_s, d) of math.hpp without its zero products (d has zeros outside M);
// keep(x) is x, or a masked x in the vector kernels.
template <unsigned M, class T, class Z>
DLSM_INLINE void add_tau(T (&tau)[6], double s, const T (&us)[3], const double* d, Z keep) {
    if constexpr (has<M, 0>())
        tau[0] += keep(s * (us[0] * d[0]));
    if constexpr (has<M, 1>())
        tau[1] += keep(s * (us[1] * d[1]));
    if constexpr (has<M, 2>())
        tau[2] += keep(s * (us[2] * d[2]));
    if constexpr (has<M, 1>() && has<M, 2>())
        tau[3] += keep(s * (0.5 * (us[1] * d[2] + us[2] * d[1])));
    else if constexpr (has<M, 2>())
        tau[3] += keep(s * (0.5 * (us[1] * d[2])));
    else if constexpr (has<M, 1>())
        tau[3] += keep(s * (0.5 * (us[2] * d[1])));
    if constexpr (has<M, 0>() && has<M, 2>())
        tau[4] += keep(s * (0.5 * (us[0] * d[2] + us[2] * d[0])));
    else if constexpr (has<M, 2>())
        tau[4] += keep(s * (0.5 * (us[0] * d[2])));
    else if constexpr (has<M, 0>())
        tau[4] += keep(s * (0.5 * (us[2] * d[0])));
    if constexpr (has<M, 0>() && has<M, 1>())
        tau[5] += keep(s * (0.5 * (us[0] * d[1] + us[1] * d[0])));
    else if constexpr (has<M, 1>())
        tau[5] += keep(s * (0.5 * (us[0] * d[1])));
    else if constexpr (has<M, 0>())
        tau[5] += keep(s * (0.5 * (us[1] * d[0])));
}

// ---- the regular form of the energy-form τ (a particle whose 18 bonds are all intact) ----
// For d = a·s and E = ε_i + ε_j, eq. 6's ½ k_s sym(û_s ⊗ d) with û_s = P(½ E d), P = I − n n, is
// exactly ⅛ k_s a² L_s(E), where (r the third axis, σ = s_p s_q, Voigt E_pq):
//   s = ±e_p:              L_pq = E_pq, L_pr = E_pr, all others 0;
//   s = s_p e_p + s_q e_q: L_pp = E_pp − E_qq = −L_qq, L_pr = E_pr + σ E_qr, L_qr = σ E_pr + E_qr,
//                          L_pq = L_rr = 0.
// Summed over the 18 directions, τ_i = ⅛ k_s a² (L_own(ε_i) + Σ_K L_K(ε_j)) with
// L_own(ε) = (4(2ε_xx − ε_yy − ε_zz), 4(2ε_yy − ε_zz − ε_xx), 4(2ε_zz − ε_xx − ε_yy), 12ε_yz,
// 12ε_xz, 12ε_xy): the same τ as the per-bond sum in exact arithmetic with a sixth of its
// operations, rounded differently (structured.cpp, "Regular form").
template <int K> struct Axes {
    static constexpr int nz = (kDir[K][0] != 0) + (kDir[K][1] != 0) + (kDir[K][2] != 0);
    // face: p the axis; edge: p < q the two axes; r the remaining one (q, r: the others for a face)
    static constexpr int p = kDir[K][0] != 0 ? 0 : (kDir[K][1] != 0 ? 1 : 2);
    static constexpr int q = nz == 1 ? (p == 0 ? 1 : 0) : (kDir[K][2] != 0 && p != 2 ? 2 : 1);
    static constexpr int r = 3 - p - q;
    static constexpr int sigma = nz == 2 ? kDir[K][p] * kDir[K][q] : 0;
};

template <class T> DLSM_INLINE void regular_own(T (&s)[6], const T* e) {
    s[0] = 4.0 * ((2.0 * e[0] - e[1]) - e[2]);
    s[1] = 4.0 * ((2.0 * e[1] - e[2]) - e[0]);
    s[2] = 4.0 * ((2.0 * e[2] - e[0]) - e[1]);
    s[3] = 12.0 * e[3];
    s[4] = 12.0 * e[4];
    s[5] = 12.0 * e[5];
}

// s += L_K(ε_j); ej(c): Voigt component c of the partner's strain.
template <int K, class T, class Ej> DLSM_INLINE void regular_add(T (&s)[6], Ej ej) {
    using A = Axes<K>;
    constexpr int pq = kVoigtOf[A::p][A::q], pr = kVoigtOf[A::p][A::r], qr = kVoigtOf[A::q][A::r];
    if constexpr (A::nz == 1) {
        s[pq] += ej(pq);
        s[pr] += ej(pr);
    } else {
        constexpr int pp = kVoigtOf[A::p][A::p], qq = kVoigtOf[A::q][A::q];
        const T t = ej(pp) - ej(qq);
        s[pp] += t;
        s[qq] -= t;
        if constexpr (A::sigma > 0) {
            const T e = ej(pr) + ej(qr);
            s[pr] += e;
            s[qr] += e;
        } else {
            const T e = ej(pr) - ej(qr);
            s[pr] += e;
            s[qr] -= e;
        }
    }
}

} // namespace
} // namespace dlsm::physics::sc
