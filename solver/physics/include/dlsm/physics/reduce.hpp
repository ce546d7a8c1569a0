#pragma once
// Reproducible global sums: the same terms give the same bits whatever their order and however
// they are split across ranks and threads. Each term is cut into three 32-bit fixed-point limbs
// relative to the global maximum magnitude (an exact reduction), limbs are summed as integers
// (exact and associative), and the result is rebuilt in double. Relative error ≤ n·2⁻⁹⁰ of the
// largest term. Collective.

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

namespace detail {
struct Limbs {
    std::vector<double> mag;          // per column: the global largest magnitude
    std::vector<int> expo;            // per column: mag < 2^expo
    std::vector<std::int64_t> limbs;  // 3 per column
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
    return std::isnan(x) ? std::numeric_limits<double>::infinity() : std::fabs(x); // NaN counts as +inf
}
void reduce_magnitudes(Comm& comm, Limbs& s); // collective: global max, exponents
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
            if (a > s.mag[c]) s.mag[c] = a;
        }
    }
    reduce_magnitudes(comm, s);
    for (std::size_t c = 0; c < nc; ++c) {
        if (!(s.mag[c] > 0) || !std::isfinite(s.mag[c])) continue;
        for (std::size_t i = 0, n = size(c); i < n; ++i) add_limbs(term(c, i), s.expo[c], &s.limbs[3 * c]);
    }
    return finish(comm, s);
}
} // namespace detail

template <class Term>
std::vector<double> reproducible_sums_of(Comm& comm, std::size_t nc, std::size_t n, Term&& term) {
    return detail::sums(comm, nc, [n](std::size_t) { return n; }, term);
}

} // namespace dlsm::physics
