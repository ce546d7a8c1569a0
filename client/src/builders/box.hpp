#pragma once
// `dlsm model box`: a rectangular block, optionally with material boxes and a uniaxial
// tension or compression load by platens on its z faces. The README demo (a brittle tension
// bar that breaks within its default run) is this builder with its defaults.

#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "builders/common.hpp"

namespace dlsm::builders {

inline constexpr double kBoxSpacing = 1e-3;         // m: default spacing (scale 1)
inline constexpr double kBoxTensileStrength = 10e6; // Pa: default σ_t, u* = σ_t d / E
inline constexpr double kBoxSmallScale = 1.0;       // the default bar is already small

// A block of a second material: particles with min ≤ x ≤ max take it (later boxes win).
// Absent properties are the base material's.
struct MaterialBox {
    Vec3 min{}, max{};                    // m
    std::optional<double> youngs_modulus; // Pa
    std::optional<double> poisson_ratio;  // 1
    std::optional<double> density;        // kg/m^3
    std::optional<double> u_ult;          // m
};

// Parses "xmin,ymin,zmin,xmax,ymax,zmax[:E[:nu[:rho[:u_ult]]]]" (m, Pa, 1, kg/m^3, m; an empty
// field keeps the base material's value). Throws Error(InvalidConfig) naming --material-box.
MaterialBox parse_material_box(const std::string& text);

enum class UniaxialLoad { None, Tension, Compression };
enum class PlatenGrip {
    Sliding, // platens prescribe z only (frictionless)
    Clamped, // platens prescribe x, y and z (bonded to rigid platens)
};

struct BoxOptions {
    std::string name = "box";
    Vec3 size{0.01, 0.01, 0.04}; // m: nominal block size (x, y, z), used when cells is absent
    std::optional<std::array<std::int64_t, 3>> cells; // lattice planes per axis (≥ 2)
    Resolution resolution;                            // scale 1: d = 1 mm
    LatticeType lattice = LatticeType::SC18;
    std::uint64_t seed = 1; // random packing generator seed
    MaterialSpec material = material_spec("rock", 36e9, 0.2, 2450, LawType::Brittle);
    double tensile_strength = kBoxTensileStrength; // Pa: gives u* = σ_t d / E unless u_ult set
    std::vector<MaterialBox> material_boxes;
    UniaxialLoad load = UniaxialLoad::Tension;
    double strain_rate = 1.0; // 1/s: nominal strain rate of the platen loading
    PlatenGrip grip = PlatenGrip::Sliding;
    RunControl run;
};

// Grid step of a lattice type: d (SC-18, random) or d/√2 (FCC-12, half the cubic cell).
double grid_step(LatticeType type, double spacing);

// The site grid of the box at spacing d (x, y, z axes). Lattice planes: SC-18 and random have
// n_x n_y n_z particles; FCC-12 about half as many (grid points with even index sum).
std::array<GridAxis, 3> box_grid(const BoxOptions& options, double spacing);

// Builds the box. Block: [0, n_x h] × [0, n_y h] × [0, n_z h] (h = grid step), sites at the
// cell centres. Materials: 0 = the base material, k = material box k (bonds between two
// materials take the higher-numbered one, so a box's boundary bonds belong to the box).
// Load (tension/compression): velocity platen `top` (face z+) moving at ±ε̇·L with area = the
// block's cross-section and gauge_length = L, the distance between the platen layers, so the
// history has top_stress (Pa) and top_strain; fixed boundary `bottom` (face z−) holds z.
// Default run: tension 2, compression 12 times the failure strain estimate over ε̇: u*/d, over
// (1 − ν)/2 for FCC-12 (no bond along the axis) (the default bar breaks at about 0.9 of it, after
// ~1,950 of its ~4,300 steps; FCC-12 after ~6,100 of ~13,300);
// no load: 20 P-wave transits of the longest side.
BuiltModel build_box(const BoxOptions& options);

} // namespace dlsm::builders
