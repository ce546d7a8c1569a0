#pragma once
// Micro–macro relations (energy equivalence under the Cauchy–Born rule; docs/PHYSICS.md):
//   k_n = 3 E / (α (1 − 2ν)),   k_s = 3 E (1 − 4ν) / (α (1 + ν)(1 − 2ν)),   α = Σl²/V
// with α of the bulk cell (SC-18: 15/d; FCC-12: 6√2/d; random packings: measured from the
// model's interior). The same k_n, k_s apply to every bond of a material whatever its length.

#include <vector>

#include "dlsm/model/model_config.hpp"
#include "dlsm/physics/state.hpp"

namespace dlsm::physics {

// Bulk lattice coefficient α (1/m): the closed form of the lattice, or `measured` (> 0) for
// random packings.
double lattice_alpha(const LatticeConfig& lattice, double measured);

struct SpringStiffness {
    double kn = 0; // N/m
    double ks = 0; // N/m
};
SpringStiffness spring_stiffness(double youngs_modulus, double poisson_ratio, double alpha);

// One BondParams per material (bond material index = material index). Throws
// Error(InvalidConfig) naming the material when a law's damage would decrease with deformation.
std::vector<BondParams> derive_bond_params(const ModelConfig& config, double alpha);

// Wave speeds of the continuum (m/s).
double p_wave_speed(const MaterialConfig& m); // laterally constrained
double s_wave_speed(const MaterialConfig& m);

} // namespace dlsm::physics
