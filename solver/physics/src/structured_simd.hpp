// Internal to structured*.cpp: the vector kernels of the SC-18 structured passes, one set per
// instruction set (structured_simd.inc compiled by structured_simd_<isa>.cpp with that set's
// flags), chosen at run time for the CPU (structured.cpp). Each computes, for `lanes`
// consecutive particles i .. i+lanes−1 whose present bonds are intact with partners at
// i + off[K] (classes 2 and 4), the scalar kernel's operations in the same order in every lane,
// so every set gives the same bits (IEEE operations only, no contraction: -ffp-contract=off).
// `masked`: some lane lacks a bond (class 4, bit K of mask[i + l] clear): its term is a +0,
// and the loads at i + off[K] + l must still be inside the local arrays (the caller checks); or
// has a broken one (bit K of live[i + l] clear: left out of the strain and shear passes, and in
// the bond pass a compression-only contact when SimdBond::contacts, as the scalar kernel does).
// Not masked: every lane has all 18 bonds. Results (and brk) are written for the lanes in
// `write` (bit l: lane l) only; the other lanes are computed and dropped (lanes a previous
// block wrote, or that another kernel serves). a_inv: the lanes' shared A⁻¹ (6 Voigt
// components), or nullptr: each lane's own entry lsq[i + l] of a_inv_table.
//
// Only plain types cross this interface: the instruction-set translation units include
// nothing but this header and structured_common.hpp.
#pragma once

#include <cstddef>
#include <cstdint>

namespace dlsm::physics::sc {

constexpr int kMaxLanes = 8;

struct SimdView {
    const double* u = nullptr;      // m: Vec3 per local particle (owned and ghosts)
    const double* strain = nullptr; // 1: Sym6 per local particle (read by the bond pass)
    double* strain_out = nullptr;   // 1: Sym6 per owned particle (written by the strain pass)
    double* f = nullptr;            // N: Vec3 per owned particle
    double* w = nullptr; // S = sym W, component-major (ShearWField): w[c · w_stride + i]
    std::size_t w_stride = 0;
    const double* d = nullptr;           // m: the 18 canonical d = a·s, [18][3]
    const double* n = nullptr;           // 1: their unit vectors, [18][3]
    const std::int64_t* off = nullptr;   // the 18 partners' local index offsets
    const std::uint32_t* mask = nullptr; // owned: bit K set if bond K is present (masked blocks)
    const std::uint32_t* live = nullptr; // owned: ... and not kBroken (a subset of mask)
    const std::uint32_t* lsq = nullptr;  // owned: entry of a_inv_table
    const double* a_inv_table = nullptr; // 1/m²: Sym6 entries (6 doubles each)
    double sum_d[3] = {0, 0, 0}; // m: Σ d over the 18 directions, summed in canonical order
};

// Constants of one block's bonds (one material) in the bond pass.
struct SimdBond {
    double kn = 0, ks = 0; // N/m
    double inv_u = 0;      // 1/u* (1/m); brittle: breaks at u_n > 0 and u_n · (1/u*) ≥ 1
    double c_tau = 0;      // ⅛ k_s a² (N·m): τ = c_tau · S in the regular form
    bool can_break = false, energy_form = true, record = false;
    bool contacts = false; // a broken bond is a compression-only contact (masked blocks)
};

struct SimdKernels {
    const char* name;
    int lanes;
    // ε_i = sym(B A⁻¹) (a_inv: the block's A⁻¹, 6 Voigt components).
    void (*strain)(const SimdView&, const double* a_inv, std::size_t i, unsigned write,
                   bool masked);
    // Bond pass with (shear = true) or without the shear spring: f, W's symmetric part S (energy
    // form) and, on record steps, energy[l] = lane l's strain energy (J); brk[l] gets bit K when
    // bond K of lane l broke; with `skew` (energy form), W's skew part K component c of lane l at
    // skew[c · kMaxLanes + l].
    void (*bond_shear)(const SimdView&, const SimdBond&, const double* a_inv, std::size_t i,
                       unsigned write, std::uint32_t* brk, double* energy, double* skew,
                       bool masked);
    void (*bond_normal)(const SimdView&, const SimdBond&, const double* a_inv, std::size_t i,
                        unsigned write, std::uint32_t* brk, double* energy, double* skew,
                        bool masked);
    // Bond pass of the energy shear form in the regular form (structured.cpp): f, energy and
    // S (K = 0: a regular particle's A⁻¹ is isotropic); brk[l] != 0 (bit K: bond K breaks): lane
    // l's results are not valid, the caller computes that particle with the scalar kernel. Valid
    // only for lanes with all 18 bonds intact (write only those); other lanes' loads must be inside
    // the arrays.
    void (*bond_regular)(const SimdView&, const SimdBond&, const double* a_inv, std::size_t i,
                         unsigned write, std::uint32_t* brk, double* energy);
    // Shear pass (energy form), symmetric parts: f_i += Σ S_j d + S_i Σd.
    void (*shear)(const SimdView&, std::size_t i, unsigned write, bool masked);
};

// nullptr where the set was not compiled in.
const SimdKernels* simd_avx512();
const SimdKernels* simd_avx2();
const SimdKernels* simd_base(); // the compiler's default instruction set, 2 lanes

} // namespace dlsm::physics::sc
