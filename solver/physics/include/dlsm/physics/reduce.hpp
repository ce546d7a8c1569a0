#pragma once
// Reproducible global sums: the same terms give the same bits whatever their order and however
// they are split across ranks and threads. Each term is cut into three 32-bit fixed-point limbs
// relative to the global maximum magnitude (an exact reduction), limbs are summed as integers
// (exact and associative), and the result is rebuilt in double. Relative error ≤ n·2⁻⁹⁰ of the
// largest term. Collective.

#include <span>
#include <vector>

#include "dlsm/physics/comm.hpp"

namespace dlsm::physics {

// Σ terms over all ranks, one sum per column: columns[c] holds this rank's terms of sum c
// (views: the terms are not copied).
std::vector<double> reproducible_sums(Comm& comm, std::span<const std::span<const double>> columns);
std::vector<double> reproducible_sums(Comm& comm, const std::vector<std::vector<double>>& columns);
double reproducible_sum(Comm& comm, std::span<const double> terms);

} // namespace dlsm::physics
