#pragma once
// `dlsm model tbm-cutter`: the seed paper's TBM cutter benchmark (section 4.2, Table II):
// slab 400 × 5 × 200 mm (x × y × z), 1 mm particles (400,000), E = 40 GPa, ν = 0.25,
// ρ = 2650 kg/m³, brittle; 100 m/s downward on a 12 mm strip at the top centre for 10 ms; all
// other faces fixed in their normal direction; dt = 1e-7 s (about 0.43 Δt_crit), 100,000 steps.
//
// Strength: the paper's u* = 1.3e-4 m with 1 mm particles would mean a tensile strength
// E u*/d = 5.2 GPa, a hundred times that of rock: almost certainly a misprint for 1.3e-6 m
// (52 MPa), which is the default here (scaled with the spacing); --u-ult overrides it.

#include <array>

#include "builders/common.hpp"

namespace dlsm::builders {

inline constexpr double kTbmSpacing = 1e-3;       // m: the paper's particle size
inline constexpr double kTbmUUlt = 1.3e-6;        // m: default u* at 1 mm (52 MPa), see above
inline constexpr double kTbmPaperUUlt = 1.3e-4;   // m: as printed in the paper
inline constexpr double kTbmDt = 1e-7;            // s: the paper's time step at 1 mm
inline constexpr double kTbmSmallScale = 0.2;     // --small: 5 mm particles, 6,400 particles
inline constexpr double kTbmSmallDuration = 1e-3; // s: --small run length

struct TbmCutterOptions {
    std::string name = "tbm-cutter";
    Vec3 size{0.4, 0.005, 0.2}; // m: slab x × y × z
    Resolution resolution;      // scale 1: d = 1 mm
    MaterialSpec material = material_spec("rock", 40e9, 0.25, 2650, LawType::Brittle);
    double cutter_width = 0.012;  // m: strip width along x, centred on the slab
    double cutter_velocity = 100; // m/s: downward
    double load_time = 0.01;      // s: the cutter moves during [0, load_time), then holds
    bool fix_y_faces = true;      // y faces fixed in y (the paper: "all other surfaces")
    RunControl run;               // default: duration 10 ms, dt = 1e-7 s × d / 1 mm
};

// The site grid at spacing d: n = max(2, round(L/d)) planes per axis (the 5 mm thickness keeps
// at least 2 layers). 400 × 5 × 200 at d = 1 mm.
std::array<GridAxis, 3> tbm_cutter_grid(const TbmCutterOptions& options, double spacing);

// Builds the slab on [0, n_x d] × [0, n_y d] × [0, n_z d]. Boundaries:
// - `cutter`: velocity (0, 0, −v) on all components, top layer, x within the band of
//   round(cutter_width / d) columns at the slab centre, all y; end = load_time, then held;
//   area = strip width × slab thickness (cutter_stress = mean contact pressure).
// - `left` (face x−) and `right` (face x+) fixed in x, `base` (face z−) fixed in z, and with
//   fix_y_faces `front` (y−) and `back` (y+) fixed in y.
// dt defaults to 1e-7 s × d / 1 mm (the paper's ratio to the stable limit, ~0.43).
BuiltModel build_tbm_cutter(const TbmCutterOptions& options);

} // namespace dlsm::builders
