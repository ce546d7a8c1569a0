#pragma once
// `dlsm model uniaxial-image`: a uniaxial tension or compression specimen built from a
// grey-scale image of a rock section (the seed paper's section 5.1): a 1 mm × 1 mm image,
// 5 µm particles (200 × 200 in the image plane × 5 layers = 200,000), E = 36 GPa, ν = 0.25,
// ρ = 2450 kg/m³, brittle; u* = 2.0e-3 µm within one mineral and 2.0e-4 µm between different
// minerals; ±0.01 mm/s on the top and bottom faces.
//
// Geometry: the image lies in the x–z plane (columns along x, rows along −z: the top row of
// the picture is the top of the specimen), y is the thickness. Each site takes the grey level
// of the pixel it falls in: column floor((i + ½) W / n_x), row floor((n_z − 1 − k + ½) H / n_z)
// for site (i, ·, k); square pixels, so the specimen height is width × H / W.
//
// Loading rate. The paper's ±0.01 mm/s on a 1 mm specimen is a nominal strain rate
// 2v/L = 2e-2 /s (the paper quotes 5e-2 /s). At 5 µm the stable step is ~1.2 ns, so reaching
// the failure strain u*/d = 4e-4 takes ~3e7 steps: the default is the paper's rate, and the
// builder reports the step count; `--small` uses 20 mm/s (40 /s, still ~40 P-wave transits of
// the specimen before failure).

#include <array>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "builders/box.hpp"
#include "builders/common.hpp"
#include "builders/grey_image.hpp"

namespace dlsm::builders {

inline constexpr double kImageSpacing = 5e-6;          // m: the paper's particle size
inline constexpr double kImageUUlt = 2.0e-9;           // m: within a mineral, at 5 µm
inline constexpr double kImageInterfaceUUlt = 2.0e-10; // m: between minerals, at 5 µm
inline constexpr double kImageVelocity = 1e-5;         // m/s: the paper's ±0.01 mm/s
inline constexpr double kImageSmallScale = 0.1;        // --small: 50 µm particles
inline constexpr double kImageSmallVelocity = 0.02;    // m/s: --small platen speed

// A mineral: the grey levels [grey_min, grey_max] (0–255) it takes; absent properties are
// the builder's defaults (E, ν, ρ, u* within the mineral).
struct MineralSpec {
    int grey_min = 0;
    int grey_max = 255;
    std::string name;
    std::optional<double> youngs_modulus; // Pa
    std::optional<double> poisson_ratio;  // 1
    std::optional<double> density;        // kg/m^3
    std::optional<double> u_ult;          // m
};

// "LO-HI:name[:E[:nu[:rho[:u_ult]]]],..." (a single level "N" for LO-HI; empty fields keep
// the defaults). Throws Error(InvalidConfig) naming --minerals and the entry.
std::vector<MineralSpec> parse_minerals(const std::string& text);
// A JSON file's text: an array (or {"minerals": [...]}) of objects with keys "grey" ([lo, hi]
// or one level), "name", and optional "youngs_modulus", "poisson_ratio", "density", "u_ult".
std::vector<MineralSpec> parse_minerals_json(const std::string& text, const std::string& file);
// The default table: "dark" 0–127 and "light" 128–255.
std::vector<MineralSpec> default_minerals();

struct UniaxialImageOptions {
    std::string name = "uniaxial-image";
    std::filesystem::path image;           // PGM or PNG
    double width = 1e-3;                   // m: physical width of the image
    std::optional<double> thickness;       // m: default 5 layers (5 d)
    Resolution resolution;                 // scale 1: d = 5 µm
    std::vector<MineralSpec> minerals;     // empty: default_minerals()
    double youngs_modulus = 36e9;          // Pa: default of every mineral
    double poisson_ratio = 0.25;           // 1
    double density = 2450;                 // kg/m^3
    std::optional<double> u_ult;           // m: within a mineral; default 2e-9 × d / 5 µm
    std::optional<double> interface_u_ult; // m: between minerals; default 2e-10 × d / 5 µm
    UniaxialLoad load = UniaxialLoad::Tension;
    double platen_velocity = kImageVelocity; // m/s: each of the two platens
    PlatenGrip grip = PlatenGrip::Sliding;
    RunControl run;
};

// The site grid for an image of w × h pixels at spacing d: n_x = max(2, round(width/d)),
// n_z = max(2, round(width·h/w / d)), n_y = max(2, round(thickness/d)).
std::array<GridAxis, 3> uniaxial_image_grid(const UniaxialImageOptions& options, int image_width,
                                            int image_height, double spacing);

// Builds the specimen from `image`. Materials: minerals 0..k−1 in table order (bonds within a
// mineral take it), then one interface material for each pair of minerals that are bonded
// (pairs in index order; harmonic-mean E, mean ν and ρ, u* = interface_u_ult). Platens `top`
// (face z+) and `bottom` (face z−) move apart (tension) or together (compression) at
// platen_velocity each; area = the x–y cross-section, gauge_length = half the distance between
// them, so each platen's _strain column is the specimen's nominal strain and _stress its
// stress. Default run: tension 3, compression 12 times u*/d over 2v/L.
BuiltModel build_uniaxial_image(const UniaxialImageOptions& options, const GreyImage& image);
// Reads options.image and builds.
BuiltModel build_uniaxial_image(const UniaxialImageOptions& options);

} // namespace dlsm::builders
