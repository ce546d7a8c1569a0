#include "dlsm/physics/reduce.hpp"

namespace dlsm::physics {

namespace detail {

void reduce_magnitudes(Comm& comm, Limbs& s) {
    const std::size_t nc = s.mag.size();
    if (nc) comm.max(s.mag.data(), static_cast<int>(nc));
    s.limbs.assign(3 * nc, 0);
    s.expo.assign(nc, 0);
    for (std::size_t c = 0; c < nc; ++c) {
        if (s.mag[c] > 0 && std::isfinite(s.mag[c])) std::frexp(s.mag[c], &s.expo[c]);
    }
}

std::vector<double> finish(Comm& comm, Limbs& s) {
    const std::size_t nc = s.mag.size();
    if (nc) comm.sum(s.limbs.data(), static_cast<int>(s.limbs.size()));
    std::vector<double> out(nc, 0.0);
    constexpr std::int64_t base = std::int64_t(1) << 32;
    for (std::size_t c = 0; c < nc; ++c) {
        if (!std::isfinite(s.mag[c])) {
            out[c] = std::numeric_limits<double>::quiet_NaN();
            continue;
        }
        if (!(s.mag[c] > 0)) continue;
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

std::vector<double> reproducible_sums(Comm& comm, std::span<const std::span<const double>> columns) {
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
