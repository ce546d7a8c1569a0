#include "dlsm/physics/reduce.hpp"

#include <cmath>
#include <cstdint>
#include <limits>

namespace dlsm::physics {

std::vector<double> reproducible_sums(Comm& comm, std::span<const std::span<const double>> columns) {
    const auto nc = columns.size();
    // Global largest magnitude per column (max is exact in any order); NaN counts as +inf.
    std::vector<double> mag(nc, 0.0);
    for (std::size_t c = 0; c < nc; ++c) {
        for (double x : columns[c]) {
            const double a = std::isnan(x) ? std::numeric_limits<double>::infinity() : std::fabs(x);
            if (a > mag[c]) mag[c] = a;
        }
    }
    if (nc) comm.max(mag.data(), static_cast<int>(nc));

    std::vector<std::int64_t> limbs(3 * nc, 0);
    std::vector<int> expo(nc, 0);
    for (std::size_t c = 0; c < nc; ++c) {
        if (!(mag[c] > 0) || !std::isfinite(mag[c])) continue;
        std::frexp(mag[c], &expo[c]); // mag < 2^expo
        for (double x : columns[c]) {
            const double y = std::ldexp(x, 32 - expo[c]); // |y| < 2^32, exact scaling
            const double l2 = std::floor(y);
            const double r1 = std::ldexp(y - l2, 32);
            const double l1 = std::floor(r1);
            const double l0 = std::floor(std::ldexp(r1 - l1, 32));
            limbs[3 * c + 0] += static_cast<std::int64_t>(l2);
            limbs[3 * c + 1] += static_cast<std::int64_t>(l1);
            limbs[3 * c + 2] += static_cast<std::int64_t>(l0);
        }
    }
    if (nc) comm.sum(limbs.data(), static_cast<int>(limbs.size()));

    std::vector<double> out(nc, 0.0);
    constexpr std::int64_t base = std::int64_t(1) << 32;
    for (std::size_t c = 0; c < nc; ++c) {
        if (!std::isfinite(mag[c])) {
            out[c] = std::numeric_limits<double>::quiet_NaN();
            continue;
        }
        if (!(mag[c] > 0)) continue;
        std::int64_t s2 = limbs[3 * c + 0], s1 = limbs[3 * c + 1], s0 = limbs[3 * c + 2];
        // Normalise carries so that s0, s1 ∈ [0, 2^32).
        s1 += s0 / base;
        s0 %= base;
        s2 += s1 / base;
        s1 %= base;
        const double v = static_cast<double>(s2) + std::ldexp(static_cast<double>(s1), -32) +
                         std::ldexp(static_cast<double>(s0), -64);
        out[c] = std::ldexp(v, expo[c] - 32);
    }
    return out;
}

std::vector<double> reproducible_sums(Comm& comm, const std::vector<std::vector<double>>& columns) {
    const std::vector<std::span<const double>> views(columns.begin(), columns.end());
    return reproducible_sums(comm, std::span<const std::span<const double>>(views));
}

double reproducible_sum(Comm& comm, std::span<const double> terms) {
    return reproducible_sums(comm, std::span<const std::span<const double>>(&terms, 1))[0];
}

} // namespace dlsm::physics
