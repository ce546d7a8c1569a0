#pragma once
// `dlsm model blast-tunnel`: the seed paper's blast wave through a rock mass with a tunnel and
// a weak layer (section 5.2): block 50 × 50 × 2 m (x horizontal, z vertical, y thickness),
// 0.125 m particles (2.56 M sites, about 2.53 M after the tunnel), E = 74 GPa, ν = 0.2,
// ρ = 2650 kg/m³, brittle u* = 2.5e-5 m (14.8 MPa, Bukit Timah granite); a triangular pulse
// on the left face between z = 20 and 24 m (P_max = 30.23 MPa, also 151.15 MPa; rise 0.5 ms,
// total 2.5 ms); a weak layer with modulus ratio 1.0 / 0.5 / 0.1 / 0.01.
//
// The paper's Figure 23 (the exact geometry) is not available. Our choices:
// - tunnel: circular, 6 m diameter, centred at x = 30 m, z = 22 m (right of centre, at the
//   charge height). The P wave (c_p = sqrt(E(1−ν)/((1+ν)(1−2ν)ρ)) ≈ 5,570 m/s) reaches its
//   near wall (x = 27 m) at 4.8 ms and the pulse has passed it by 7.4 ms: with a tunnel at
//   x = 35 m nothing would reach it within the paper's 5 ms.
// - weak layer: a vertical band 1 m wide centred at x = 20 m, through the whole height and
//   thickness; its bonds and the bonds joining it to the rock take its material (E × ratio,
//   same ν, ρ and u*).
// - detection point `ppv` at x = 24 m, z = 22 m, mid-thickness (between the layer and the
//   tunnel); probe `wall` at the tunnel's near wall (x = 27 m, z = 22 m).
// - boundaries: `charge` (pressure, left face, 20 ≤ z ≤ 24 m); viscous (non-reflecting) faces
//   `right`, `top`, `bottom` and the rest of the left face (`left_lower`, `left_upper`, unless
//   left_viscous is false: then that face is free); `front`/`back` (y faces) fixed in y:
//   plane strain.
// - duration 8 ms (the paper shows 5 ms): the whole pulse passes the detection point and the
//   tunnel.

#include <array>

#include "builders/common.hpp"

namespace dlsm::builders {

inline constexpr double kBlastSpacing = 0.125;     // m: the paper's particle size
inline constexpr double kBlastUUlt = 2.5e-5;       // m: the paper's u* at 0.125 m
inline constexpr double kBlastPeak = 30.23e6;      // Pa: the paper's first load case
inline constexpr double kBlastHighPeak = 151.15e6; // Pa: the paper's second load case
inline constexpr double kBlastSmallScale = 0.125;  // --small: 1 m particles (~5,000)

struct BlastTunnelOptions {
    std::string name = "blast-tunnel";
    Vec3 size{50, 2, 50};  // m: x, y (thickness), z
    Resolution resolution; // scale 1: d = 0.125 m
    MaterialSpec material = material_spec("rock", 74e9, 0.2, 2650, LawType::Brittle);
    double tunnel_diameter = 6;     // m
    double tunnel_x = 30;           // m: tunnel centre
    double tunnel_z = 22;           // m
    double charge_zmin = 20;        // m: pressure band on the left face
    double charge_zmax = 24;        // m
    double peak = kBlastPeak;       // Pa
    double rise = 0.5e-3;           // s
    double pulse_duration = 2.5e-3; // s: total
    double weak_ratio = 1.0;        // 1: E_layer / E_rock
    double weak_x = 20;             // m: centre of the layer
    double weak_width = 1;          // m
    double probe_x = 24;            // m: detection point `ppv`
    double probe_z = 22;            // m
    bool left_viscous = true;       // viscous left face outside the charge (else free)
    RunControl run;                 // default duration 8 ms
};

// The site grid at spacing d: n = max(2, round(L/d)) planes per axis.
std::array<GridAxis, 3> blast_tunnel_grid(const BlastTunnelOptions& options, double spacing);

// Builds the model on [0, n_x d] × [0, n_y d] × [0, n_z d]; materials 0 = rock, 1 = weak
// layer. u* defaults to 2.5e-5 m × d / 0.125 m (the paper's strength at any spacing).
BuiltModel build_blast_tunnel(const BlastTunnelOptions& options);

} // namespace dlsm::builders
