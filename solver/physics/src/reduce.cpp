#include "dlsm/physics/reduce.hpp"

#include <algorithm>
#include <bit>

namespace dlsm::physics {

namespace detail {

void reduce_magnitudes(Comm& comm, Limbs& s) {
    const std::size_t nc = s.mag.size();
    if (nc)
        comm.max(s.mag.data(), static_cast<int>(nc));
    s.limbs.assign(3 * nc, 0);
    s.expo.assign(nc, 0);
    for (std::size_t c = 0; c < nc; ++c) {
        if (s.mag[c] > 0 && std::isfinite(s.mag[c]))
            std::frexp(s.mag[c], &s.expo[c]);
    }
}

std::vector<double> finish(Comm& comm, Limbs& s) {
    const std::size_t nc = s.mag.size();
    if (nc)
        comm.sum(s.limbs.data(), static_cast<int>(s.limbs.size()));
    std::vector<double> out(nc, 0.0);
    constexpr std::int64_t base = std::int64_t(1) << 32;
    for (std::size_t c = 0; c < nc; ++c) {
        if (!std::isfinite(s.mag[c])) {
            out[c] = std::numeric_limits<double>::quiet_NaN();
            continue;
        }
        if (!(s.mag[c] > 0))
            continue;
        std::int64_t s2 = s.limbs[3 * c + 0], s1 = s.limbs[3 * c + 1], s0 = s.limbs[3 * c + 2];
        // Normalise carries so that s0, s1 ∈ [0, 2^32).
        s1 += s0 / base;
        s0 %= base;
        s2 += s1 / base;
        s1 %= base;
        const double v = static_cast<double>(s2) + std::ldexp(static_cast<double>(s1), -32) +
                         std::ldexp(static_cast<double>(s0), -64);
        out[c] = std::ldexp(v, s.expo[c] - 32);
    }
    return out;
}

} // namespace detail

double ExactSum::value() {
    if (nonfinite_)
        return std::numeric_limits<double>::quiet_NaN();
    normalise();
    // The magnitude as digits in [0, 2^32) and a sign (negate a negative sum digit by digit).
    std::array<std::int64_t, kDigits> m = d_;
    const bool negative = m[kDigits - 1] < 0;
    if (negative) {
        std::int64_t carry = 0;
        for (int k = 0; k < kDigits; ++k) {
            const std::int64_t v = -m[std::size_t(k)] + carry;
            carry = k + 1 < kDigits ? (v >> 32) : 0;
            m[std::size_t(k)] = k + 1 < kDigits ? (v & 0xFFFFFFFF) : v;
        }
    }
    int top = kDigits - 1;
    while (top >= 0 && m[std::size_t(top)] == 0)
        --top;
    if (top < 0)
        return 0.0;
    // The top 64 bits from the highest non-zero digit on, the bits below folded into a sticky
    // last bit, converted once: the exact sum correctly rounded (but for a subnormal result,
    // which ldexp rounds again).
    auto digit = [&](int k) {
        return k >= 0 ? std::uint64_t(m[std::size_t(k)]) : std::uint64_t(0);
    };
    const std::uint64_t hi = (digit(top) << 32) | digit(top - 1); // ≥ 2^32
    const std::uint64_t lo = digit(top - 2);
    const int shift = std::countl_zero(hi); // < 32
    std::uint64_t u = hi << shift;
    if (shift > 0)
        u |= lo >> (32 - shift);
    bool sticky = shift > 0 ? (lo & ((std::uint64_t(1) << (32 - shift)) - 1)) != 0 : lo != 0;
    for (int k = top - 3; k >= 0 && !sticky; --k)
        sticky = m[std::size_t(k)] != 0;
    if (sticky)
        u |= 1;
    const double v = std::ldexp(static_cast<double>(u), 32 * (top - 1) - shift - 1074);
    return negative ? -v : v;
}

std::vector<double> exact_sums(Comm& comm, std::span<ExactSum> sums) {
    const std::size_t n = sums.size();
    std::vector<std::int64_t> digits(n * ExactSum::kDigits + n);
    for (std::size_t c = 0; c < n; ++c) {
        sums[c].normalise();
        std::copy(sums[c].digits().begin(), sums[c].digits().end(),
                  digits.begin() + std::ptrdiff_t(c * ExactSum::kDigits));
        digits[n * ExactSum::kDigits + c] = sums[c].nonfinite() ? 1 : 0;
    }
    // normalised digits are < 2^32 in magnitude: their sum over ranks cannot overflow
    if (n)
        comm.sum(digits.data(), int(digits.size()));
    std::vector<double> out(n);
    for (std::size_t c = 0; c < n; ++c) {
        std::copy_n(digits.begin() + std::ptrdiff_t(c * ExactSum::kDigits), ExactSum::kDigits,
                    sums[c].digits().begin());
        sums[c].nonfinite() = digits[n * ExactSum::kDigits + c] != 0;
        out[c] = sums[c].value();
    }
    return out;
}

std::vector<double> reproducible_sums(Comm& comm,
                                      std::span<const std::span<const double>> columns) {
    return detail::sums(
        comm, columns.size(), [&](std::size_t c) { return columns[c].size(); },
        [&](std::size_t c, std::size_t i) { return columns[c][i]; });
}

std::vector<double> reproducible_sums(Comm& comm, const std::vector<std::vector<double>>& columns) {
    const std::vector<std::span<const double>> views(columns.begin(), columns.end());
    return reproducible_sums(comm, std::span<const std::span<const double>>(views));
}

double reproducible_sum(Comm& comm, std::span<const double> terms) {
    return reproducible_sums(comm, std::span<const std::span<const double>>(&terms, 1))[0];
}

} // namespace dlsm::physics
