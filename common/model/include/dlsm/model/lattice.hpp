#pragma once
// Lattice builders: particles and bonds filling a shape, with material regions. Pure geometry
// (no physics, no I/O): used by the client's model builders (the preprocessor) and by tests.
// Particle ids are 0..N−1 in build order (x fastest, then y, then z); bonds are each listed
// once with a < b, sorted by (a, b).

#include <cstdint>
#include <vector>

#include "dlsm/model/model_config.hpp"
#include "dlsm/model/model_data.hpp"

namespace dlsm {

struct MaterialRegion {
    Region region;    // Face regions refer to the lattice box [box_min, box_max]
    int material = 0; // index into the model's materials; later entries win
};

// The bond material of a bond joining particles of two different materials.
struct InterfaceRule {
    int material_a = 0;
    int material_b = 0;
    int bond_material = 0;
};

struct LatticeSpec {
    LatticeType type = LatticeType::SC18;
    double spacing = 0;     // m: nearest-neighbour distance d
    double cutoff = 0;      // m: Random bond search radius; default (0) 1.5 d
    double jitter = 0.25;   // Random: positions displaced uniformly by up to ±jitter·d
    std::uint64_t seed = 1; // Random: generator seed (same seed → same packing)
    Vec3 box_min{};         // m: lattice sites are generated in [box_min, box_max]
    Vec3 box_max{};
    std::array<bool, 3> periodic{false, false, false}; // bonds wrap across the box
    std::vector<Region> keep;  // a site is kept if inside any (empty: keep all)
    std::vector<Region> holes; // then removed if inside any (tunnels, notches)
    int default_material = 0;
    std::vector<MaterialRegion> materials;
    // Bonds between different materials use the matching rule (either order); without one
    // they take the smaller of the two material indices.
    std::vector<InterfaceRule> interfaces;
};

// Builds the lattice. Throws Error(InvalidConfig) for a non-positive spacing, an empty or
// inverted box, or a periodic box whose period is not a whole number of cells (SC-18, FCC12)
// or shorter than twice the bond cutoff.
ModelData build_lattice(const LatticeSpec& spec);

// Reference geometry of a lattice's bulk cell: V = cell volume per particle (m^3) and
// Σl² = sum of squared bond lengths per particle, each bond once (m^2), so that the
// micro–macro coefficient α = Σl²/V. SC-18: V = d³, Σl² = 15 d²; FCC-12: V = d³/√2,
// Σl² = 6 d². Random packings have no closed form (the solver measures α from the data).
struct BulkCell {
    double volume = 0;
    double sum_l2 = 0;
};
BulkCell bulk_cell(LatticeType type, double spacing);

} // namespace dlsm
