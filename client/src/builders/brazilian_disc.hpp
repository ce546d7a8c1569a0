#pragma once
// `dlsm model brazilian-disc`: the seed paper's Brazilian disc (section 4.1): D = 50 mm,
// t = 10 mm, E = 36 GPa, ν = 0.2, ρ = 2450 kg/m³, brittle; diametral compression by two
// flat platens. The paper's models have 2,445 (A) / 19,760 (B) / 78,500 / 157,200 (C)
// particles (SC-18 spacings 2.0 / 1.0 / 0.63 / 0.5 mm).

#include <array>
#include <cstdint>

#include "builders/common.hpp"

namespace dlsm::builders {

inline constexpr double kDiscSpacing = 0.5e-3; // m: scale 1 = the paper's largest model
inline constexpr std::array<std::int64_t, 4> kDiscPaperParticles{2445, 19760, 78500, 157200};
inline constexpr std::int64_t kDiscSmallParticles = 2445; // --small: the paper's model A
inline constexpr double kDiscTensileStrength = 10e6;      // Pa: default σ_t, u* = σ_t d / E

struct BrazilianDiscOptions {
    std::string name = "brazilian-disc";
    double diameter = 0.05;  // m
    double thickness = 0.01; // m (along y, the disc axis)
    Resolution resolution;   // scale 1: d = 0.5 mm (156,900 particles)
    MaterialSpec material = material_spec("rock", 36e9, 0.2, 2450, LawType::Brittle);
    double tensile_strength = kDiscTensileStrength; // Pa: gives u* = σ_t d / E unless u_ult set
    double platen_velocity = 0.025; // m/s: each platen towards the centre (ε̇ = 2v/D = 1/s)
    double platen_width = 0.008;    // m: the platen reaches down to the first row this wide
    RunControl run;
};

// Number of particles of the disc at spacing d (exact: the count build_brazilian_disc makes).
double brazilian_disc_count(const BrazilianDiscOptions& options, double spacing);

// Builds the disc. Geometry: centre at the origin, axis along y (the disc lies in the x–z
// plane), sites (i d, y_j, k d) with the centre on a site, so that the lattice is symmetric
// about both loading planes; n_y = max(2, round(t/d)) layers across the thickness.
//
// Platens `top` and `bottom`: velocity boundaries on flat caps (Face z+ / z− regions): every
// row from the pole down to the first row at least `platen_width` wide (one or two rows at the
// paper's resolutions), moving towards the centre at `platen_velocity` (x and z prescribed,
// y free).
//
// The tensile-strength trick: `area` = π D t / 2 with the velocity along the loading axis, so
// that the history column <platen>_stress = P / (π D t / 2) = 2P / (π D t) is directly the
// indirect (Brazilian) tensile stress σ_t at the disc centre; t is the represented thickness
// n_y d. `gauge_length` = D / 2, so that <platen>_strain (one platen's displacement over D/2)
// is the nominal diametral strain of the two platens together.
//
// Loading rate (quasi-static): v = 0.025 m/s per platen, a nominal strain rate 2v/D = 1/s.
// Failure comes at a diametral strain of about 2 u*/d, after ~0.6 ms (model A with the default
// 10 MPa bond strength: splits at 2P/(πDt) ≈ 5.2 MPa, 0.55 ms), some 40 P-wave transits of the
// disc (D / c ≈ 13 µs): the stress field is in equilibrium, the platens' start-up wave
// (ρ c v ≈ 0.2 MPa) is small against the strength, and at 0.5 mm the run stays near the
// paper's 20,000 cycles. Default duration: 5 times u*/d over 2v/D (1.4 ms with the defaults),
// so the run shows the split and the post-peak response.
BuiltModel build_brazilian_disc(const BrazilianDiscOptions& options);

} // namespace dlsm::builders
