#pragma once
// Reproducible global sums: the same terms give the same bits whatever their order and however
// they are split across ranks and threads. Each term is cut into three 32-bit fixed-point limbs
// relative to the global maximum magnitude (an exact reduction), limbs are summed as integers
// (exact and associative), and the result is rebuilt in double. Relative error ≤ n·2⁻⁹⁰ of the
// largest term. Collective.

#include <array>
#include <bit>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <span>
#include <vector>

#include "dlsm/physics/comm.hpp"

namespace dlsm::physics {

// Σ terms over all ranks, one sum per column: columns[c] holds this rank's terms of sum c
// (views: the terms are not copied).
std::vector<double> reproducible_sums(Comm& comm, std::span<const std::span<const double>> columns);
std::vector<double> reproducible_sums(Comm& comm, const std::vector<std::vector<double>>& columns);
double reproducible_sum(Comm& comm, std::span<const double> terms);

// The same sums of terms that are computed, not stored: term(c, i) is term i of column c on this
// rank, i < n, and must return the same value each time it is asked (it is asked twice: for the
// magnitude, then for the limbs). No per-term array is held.
template <class Term>
std::vector<double> reproducible_sums_of(Comm& comm, std::size_t nc, std::size_t n, Term&& term);

// An exact sum of doubles built one term at a time, with no per-term storage (for sums whose
// terms are computed inside a pass: the record steps' kinetic and strain energies). A fixed-point
// accumulator over the whole double range (Kulisch): term x = m·2^(s−1074) adds m·2^s in 32-bit
// digits held in 64-bit integers. Adding is exact and commutative, so any order of the terms
// and any split across threads (merge) and ranks (exact_sums) hold the same value; it is rounded
// once per sum, in exact_sums. Not thread-safe: one per thread, merged after the loop.
class ExactSum {
public:
    // 2^(32·kDigits) exceeds 2^(2098 + 64): any double's bits, summed up to 2^63 times.
    static constexpr int kDigits = 68;

    void add(double x) {
        const std::uint64_t bits = std::bit_cast<std::uint64_t>(x);
        const unsigned e = unsigned(bits >> 52) & 0x7FFu;
        if (e == 0x7FFu) {
            nonfinite_ = true; // ±inf or NaN: the sum is NaN
            return;
        }
        std::uint64_t m = bits & ((std::uint64_t(1) << 52) - 1);
        unsigned s = 0;
        if (e != 0) {
            m |= std::uint64_t(1) << 52;
            s = e - 1;
        }
        if (m == 0)
            return;
        const unsigned k = s / 32, r = s % 32;
        const std::uint64_t lo = (m & 0xFFFFFFFFu) << r; // < 2^63
        const std::uint64_t hi = (m >> 32) << r;         // < 2^52
        std::int64_t d0 = std::int64_t(lo & 0xFFFFFFFFu);
        std::int64_t d1 = std::int64_t(lo >> 32) + std::int64_t(hi & 0xFFFFFFFFu); // < 2^33
        std::int64_t d2 = std::int64_t(hi >> 32);
        if (bits >> 63) {
            d0 = -d0;
            d1 = -d1;
            d2 = -d2;
        }
        d_[k] += d0;
        d_[k + 1] += d1;
        d_[k + 2] += d2;
        // each add moves a digit by < 2^33: normalised digits (< 2^32) take 2^29 more safely
        if (++pending_ == (std::uint32_t(1) << 29))
            normalise();
    }
    void merge(const ExactSum& o) {
        ExactSum b = o;
        b.normalise();
        normalise();
        for (int k = 0; k < kDigits; ++k)
            d_[std::size_t(k)] += b.d_[std::size_t(k)];
        nonfinite_ = nonfinite_ || o.nonfinite_;
        normalise();
    }
    void clear() { *this = ExactSum{}; }
    // Carries propagated: digits 0 .. kDigits−2 in [0, 2^32), the last one signed. The same
    // exact value always has the same normalised digits.
    void normalise() {
        std::int64_t carry = 0;
        for (int k = 0; k + 1 < kDigits; ++k) {
            const std::int64_t v = d_[std::size_t(k)] + carry;
            carry = v >> 32; // floor(v / 2^32) (arithmetic shift)
            d_[std::size_t(k)] = v & 0xFFFFFFFF;
        }
        d_[kDigits - 1] += carry;
        pending_ = 0;
    }
    const std::array<std::int64_t, kDigits>& digits() const { return d_; }
    std::array<std::int64_t, kDigits>& digits() { return d_; }
    bool nonfinite() const { return nonfinite_; }
    bool& nonfinite() { return nonfinite_; }
    // The value rounded to double (normalises first).
    double value();

private:
    std::array<std::int64_t, kDigits> d_{};
    std::uint32_t pending_ = 0;
    bool nonfinite_ = false;
};

// Collective: sums[c] summed over all ranks (each rank passes its own accumulators, in the same
// order), normalised in place to the global sum, and rounded to double: the same bits for the
// same terms on any ranks and threads. NaN where some term was not finite.
std::vector<double> exact_sums(Comm& comm, std::span<ExactSum> sums);

namespace detail {
struct Limbs {
    std::vector<double> mag;         // per column: the global largest magnitude
    std::vector<int> expo;           // per column: mag < 2^expo
    std::vector<std::int64_t> limbs; // 3 per column
};
// Scaled limbs of x relative to 2^expo, added to l[0..2].
inline void add_limbs(double x, int expo, std::int64_t* l) {
    const double y = std::ldexp(x, 32 - expo); // |y| < 2^32, exact scaling
    const double l2 = std::floor(y);
    const double r1 = std::ldexp(y - l2, 32);
    const double l1 = std::floor(r1);
    const double l0 = std::floor(std::ldexp(r1 - l1, 32));
    l[0] += static_cast<std::int64_t>(l2);
    l[1] += static_cast<std::int64_t>(l1);
    l[2] += static_cast<std::int64_t>(l0);
}
inline double magnitude(double x) {
    return std::isnan(x) ? std::numeric_limits<double>::infinity()
                         : std::fabs(x); // NaN counts as +inf
}
void reduce_magnitudes(Comm& comm, Limbs& s);     // collective: global max, exponents
std::vector<double> finish(Comm& comm, Limbs& s); // collective: global limb sums, rebuilt
} // namespace detail

namespace detail {
// The two passes over column c's size(c) terms term(c, i): magnitudes, then limbs.
template <class Size, class Term>
std::vector<double> sums(Comm& comm, std::size_t nc, const Size& size, const Term& term) {
    Limbs s;
    s.mag.assign(nc, 0.0);
    for (std::size_t c = 0; c < nc; ++c) {
        for (std::size_t i = 0, n = size(c); i < n; ++i) {
            const double a = magnitude(term(c, i));
            if (a > s.mag[c])
                s.mag[c] = a;
        }
    }
    reduce_magnitudes(comm, s);
    for (std::size_t c = 0; c < nc; ++c) {
        if (!(s.mag[c] > 0) || !std::isfinite(s.mag[c]))
            continue;
        for (std::size_t i = 0, n = size(c); i < n; ++i)
            add_limbs(term(c, i), s.expo[c], &s.limbs[3 * c]);
    }
    return finish(comm, s);
}
} // namespace detail

template <class Term>
std::vector<double> reproducible_sums_of(Comm& comm, std::size_t nc, std::size_t n, Term&& term) {
    return detail::sums(
        comm, nc, [n](std::size_t) { return n; }, term);
}

} // namespace dlsm::physics
