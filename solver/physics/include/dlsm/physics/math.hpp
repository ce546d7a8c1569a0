#pragma once
// Small fixed-size vector and tensor helpers for the physics kernels. Header-only, no
// allocation. Symmetric tensors are Sym6 in Voigt order xx, yy, zz, yz, xz, xy (tensor
// components). Every function evaluates its terms in a fixed order, so that the same inputs
// give the same bits on any rank or thread (the determinism contract).

#include <algorithm>
#include <array>
#include <cmath>

#include "dlsm/model/model_config.hpp"

namespace dlsm::physics {

using dlsm::Sym6;
using dlsm::Vec3;
using Mat3 = std::array<double, 9>; // row-major general 3×3

inline Vec3 operator+(const Vec3& a, const Vec3& b) {
    return {a[0] + b[0], a[1] + b[1], a[2] + b[2]};
}
inline Vec3 operator-(const Vec3& a, const Vec3& b) {
    return {a[0] - b[0], a[1] - b[1], a[2] - b[2]};
}
inline Vec3 operator*(double s, const Vec3& a) {
    return {s * a[0], s * a[1], s * a[2]};
}
inline Vec3& operator+=(Vec3& a, const Vec3& b) {
    a[0] += b[0];
    a[1] += b[1];
    a[2] += b[2];
    return a;
}
inline Vec3& operator-=(Vec3& a, const Vec3& b) {
    a[0] -= b[0];
    a[1] -= b[1];
    a[2] -= b[2];
    return a;
}
inline double dot(const Vec3& a, const Vec3& b) {
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}
inline double norm(const Vec3& a) {
    return std::sqrt(dot(a, a));
}

// s · a for a symmetric tensor s.
inline Vec3 mul(const Sym6& s, const Vec3& a) {
    return {s[0] * a[0] + s[5] * a[1] + s[4] * a[2], s[5] * a[0] + s[1] * a[1] + s[3] * a[2],
            s[4] * a[0] + s[3] * a[1] + s[2] * a[2]};
}
inline Vec3 mul(const Mat3& m, const Vec3& a) {
    return {m[0] * a[0] + m[1] * a[1] + m[2] * a[2], m[3] * a[0] + m[4] * a[1] + m[5] * a[2],
            m[6] * a[0] + m[7] * a[1] + m[8] * a[2]};
}
inline Sym6 operator+(const Sym6& a, const Sym6& b) {
    return {a[0] + b[0], a[1] + b[1], a[2] + b[2], a[3] + b[3], a[4] + b[4], a[5] + b[5]};
}
inline Sym6 scaled(double s, const Sym6& a) {
    return {s * a[0], s * a[1], s * a[2], s * a[3], s * a[4], s * a[5]};
}
inline Mat3 operator+(const Mat3& a, const Mat3& b) {
    Mat3 r;
    for (int k = 0; k < 9; ++k)
        r[k] = a[k] + b[k];
    return r;
}

// The symmetric part ½(m + mᵀ) (Voigt) and the skew part ½(m − mᵀ) of a general matrix, the
// skew part as its three upper entries (K_yz, K_xz, K_xy); from_parts(S, K) = S + K.
inline Sym6 sym_part(const Mat3& m) {
    return {m[0], m[4], m[8], 0.5 * (m[5] + m[7]), 0.5 * (m[2] + m[6]), 0.5 * (m[1] + m[3])};
}
inline Vec3 skew_part(const Mat3& m) {
    return {0.5 * (m[5] - m[7]), 0.5 * (m[2] - m[6]), 0.5 * (m[1] - m[3])};
}
inline Mat3 from_parts(const Sym6& s, const Vec3& k) {
    return {s[0],        s[5] + k[2], s[4] + k[1], s[5] - k[2], s[1],
            s[3] + k[0], s[4] - k[1], s[3] - k[0], s[2]};
}
// K a for the skew matrix of k = (K_yz, K_xz, K_xy): (K_xy a_y + K_xz a_z, K_yz a_z − K_xy a_x,
// −(K_xz a_x + K_yz a_y)).
inline Vec3 skew_mul(const Vec3& k, const Vec3& a) {
    return {k[2] * a[1] + k[1] * a[2], k[0] * a[2] - k[2] * a[0], -(k[1] * a[0] + k[0] * a[1])};
}
inline bool is_zero(const Vec3& a) {
    return a[0] == 0.0 && a[1] == 0.0 && a[2] == 0.0;
}

// a ⊗ b accumulated into a general matrix: m += a bᵀ.
inline void add_outer(Mat3& m, const Vec3& a, const Vec3& b) {
    for (int r = 0; r < 3; ++r) {
        m[3 * r + 0] += a[r] * b[0];
        m[3 * r + 1] += a[r] * b[1];
        m[3 * r + 2] += a[r] * b[2];
    }
}
// sym(a ⊗ b) scaled by s accumulated into a symmetric tensor.
inline void add_sym_outer(Sym6& t, double s, const Vec3& a, const Vec3& b) {
    t[0] += s * (a[0] * b[0]);
    t[1] += s * (a[1] * b[1]);
    t[2] += s * (a[2] * b[2]);
    t[3] += s * (0.5 * (a[1] * b[2] + a[2] * b[1]));
    t[4] += s * (0.5 * (a[0] * b[2] + a[2] * b[0]));
    t[5] += s * (0.5 * (a[0] * b[1] + a[1] * b[0]));
}
// a ⊗ a accumulated into a symmetric tensor.
inline void add_self_outer(Sym6& t, const Vec3& a) {
    t[0] += a[0] * a[0];
    t[1] += a[1] * a[1];
    t[2] += a[2] * a[2];
    t[3] += a[1] * a[2];
    t[4] += a[0] * a[2];
    t[5] += a[0] * a[1];
}
// sym(m · s) for a general m and symmetric s.
inline Sym6 sym_product(const Mat3& m, const Sym6& s) {
    // (m s)_rc = Σ_k m_rk s_kc
    auto sv = [&](int r, int c) {
        static constexpr int idx[3][3] = {{0, 5, 4}, {5, 1, 3}, {4, 3, 2}};
        return s[idx[r][c]];
    };
    auto ms = [&](int r, int c) {
        return m[3 * r + 0] * sv(0, c) + m[3 * r + 1] * sv(1, c) + m[3 * r + 2] * sv(2, c);
    };
    return {ms(0, 0),
            ms(1, 1),
            ms(2, 2),
            0.5 * (ms(1, 2) + ms(2, 1)),
            0.5 * (ms(0, 2) + ms(2, 0)),
            0.5 * (ms(0, 1) + ms(1, 0))};
}
// The general product a · b of two symmetric tensors (not symmetric in general).
inline Mat3 product(const Sym6& a, const Sym6& b) {
    static constexpr int idx[3][3] = {{0, 5, 4}, {5, 1, 3}, {4, 3, 2}};
    Mat3 r;
    for (int i = 0; i < 3; ++i) {
        for (int j = 0; j < 3; ++j) {
            r[3 * i + j] = a[idx[i][0]] * b[idx[0][j]] + a[idx[i][1]] * b[idx[1][j]] +
                           a[idx[i][2]] * b[idx[2][j]];
        }
    }
    return r;
}

inline double trace(const Sym6& s) {
    return s[0] + s[1] + s[2];
}
inline double det(const Sym6& s) {
    return s[0] * (s[1] * s[2] - s[3] * s[3]) - s[5] * (s[5] * s[2] - s[3] * s[4]) +
           s[4] * (s[5] * s[3] - s[1] * s[4]);
}

// A particle's least-squares set A = Σ x⊗x over its intact bonds gives a strain only when
// λ_min(A) ≥ kLsqMinEigenRatio · tr(A)/3. A nearly coplanar set (a random-lattice particle
// left with a few bonds by fracture) has λ_min → 0, and A⁻¹ amplifies the symmetric part of the
// fitted gradient, hence the energy form's shear stiffness, by up to tr(A)/(3 λ_min): 10⁶ under
// the bare invertibility test, which made the default random-lattice bar diverge once bonds
// broke (issue 27, finding 5; docs/PHYSICS.md). 0.05: amplification ≤ 20; no intact SC-18,
// FCC-12 or random-lattice particle of the builders' bars is below it (their elastic runs are
// bit-identical with and without the test).
inline constexpr double kLsqMinEigenRatio = 0.05;

// The smallest eigenvalue of a symmetric matrix (Smith's trigonometric solution of the
// characteristic cubic; exact for a multiple of the identity).
inline double min_eigenvalue(const Sym6& a) {
    const double p1 = a[3] * a[3] + a[4] * a[4] + a[5] * a[5];
    const double q = trace(a) / 3.0;
    if (p1 == 0) // diagonal
        return std::min({a[0], a[1], a[2]});
    const double p2 =
        (a[0] - q) * (a[0] - q) + (a[1] - q) * (a[1] - q) + (a[2] - q) * (a[2] - q) + 2.0 * p1;
    const double p = std::sqrt(p2 / 6.0);
    const Sym6 b{(a[0] - q) / p, (a[1] - q) / p, (a[2] - q) / p, a[3] / p, a[4] / p, a[5] / p};
    const double r = std::clamp(det(b) / 2.0, -1.0, 1.0);
    const double phi = std::acos(r) / 3.0;
    // eigenvalues q + 2p cos(φ + 2πk/3); k = 1 gives the smallest
    return q + 2.0 * p * std::cos(phi + 2.0943951023931957);
}

// Inverse of a symmetric matrix, or false when it is ill-conditioned:
// det(A) < 1e-6 · (tr A / 3)³ (fewer than three non-coplanar bonds).
inline bool invert_sym(const Sym6& a, Sym6& inv) {
    const double d = det(a);
    const double t = trace(a) / 3.0;
    if (!(t > 0) || !(d >= 1e-6 * t * t * t))
        return false;
    const double c00 = a[1] * a[2] - a[3] * a[3];
    const double c11 = a[0] * a[2] - a[4] * a[4];
    const double c22 = a[0] * a[1] - a[5] * a[5];
    const double c12 = a[4] * a[5] - a[0] * a[3]; // cofactor (1,2)
    const double c02 = a[5] * a[3] - a[1] * a[4]; // cofactor (0,2)
    const double c01 = a[3] * a[4] - a[5] * a[2]; // cofactor (0,1)
    const double r = 1.0 / d;
    inv = {c00 * r, c11 * r, c22 * r, c12 * r, c02 * r, c01 * r};
    return true;
}

} // namespace dlsm::physics
