#pragma once
// Pieces shared by the model builders (the preprocessor behind `dlsm model <builder>`).
// Builders are plain functions from an options struct to a BuiltModel: no CLI, no I/O (the
// image builder reads its image), so that tests call them directly. Units are SI throughout.
//
// Conventions every builder follows:
// - Resolution. `Resolution::scale` S gives the spacing d = d_paper / S: S = 1 is the paper's
//   model, S = 0.2 five times coarser (about S³ as many particles in a solid block, S² in a slab
//   whose thin side keeps its minimum number of layers). `spacing` sets d directly and
//   `particles` asks for d such that the model has about N particles. At most one is given.
// - Sizes are represented by whole particle layers: along an axis of nominal length L the
//   builder puts n = max(n_min, round(L / d)) sites at the centres of n cells of width d,
//   centred on the nominal block, so the represented length is n·d.
// - Strength. A brittle SC-18 bond breaks at u*; the lattice's tensile strength is about
//   E u* / d. When the user does not give u*, builders scale the paper's u* with d (u* =
//   u*_paper · d / d_paper) so that a coarse model keeps the paper's strength.
// - Bands (cutter strip, weak layer, charge) are selected with bounds half-way between lattice
//   planes, so a band of width w holds exactly max(1, round(w / d)) planes.

#include <array>
#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "dlsm/base/error.hpp"
#include "dlsm/model/lattice.hpp"
#include "dlsm/model/model_config.hpp"
#include "dlsm/model/model_data.hpp"

namespace dlsm::builders {

// A builder's result: the configuration (canonical: it went through to_json/parse) and the
// particles and bonds, consistent with each other (validate_model passed). `notes` are lines
// for the user (choices made, estimates), printed by the CLI.
struct BuiltModel {
    ModelConfig config;
    ModelData data;
    std::vector<std::string> notes;
};

// How fine the lattice is; at most one field set (none: the builder's default spacing).
struct Resolution {
    std::optional<double> scale;           // 1: d = paper spacing / scale, > 0
    std::optional<double> spacing;         // m: d, > 0
    std::optional<std::int64_t> particles; // target particle count, ≥ 1
};

// Resolves a Resolution to a spacing (m). `paper_spacing` is the builder's default (scale 1);
// `count(d)` is the builder's particle count at spacing d (exact or a close estimate; not
// increasing with d). For `particles` the spacing whose count is nearest the target is
// searched by bisection. Throws Error(InvalidConfig) naming the option for a bad value.
double resolve_spacing(const Resolution& res, double paper_spacing,
                       const std::function<double(double)>& count);

// Rock material as given by the user or the builder's defaults.
struct MaterialSpec {
    std::string name = "rock";
    double youngs_modulus = 0; // Pa
    double poisson_ratio = 0;  // 1
    double density = 0;        // kg/m^3
    LawType law = LawType::Brittle;
    std::optional<double> u_ult;       // m: absent → the builder's (scaled) default
    double delta1 = 0.3, delta2 = 0.6; // 1: bilinear / trilinear / nonlinear only
    double k_red = 0.5, beta = 0.3;    // 1: trilinear / nonlinear only
    double friction = 0;               // 1: Coulomb coefficient of contacts
};

// A MaterialSpec with the given elastic constants and law, the rest default.
inline MaterialSpec material_spec(std::string name, double youngs_modulus, double poisson_ratio,
                                  double density, LawType law) {
    MaterialSpec m;
    m.name = std::move(name);
    m.youngs_modulus = youngs_modulus;
    m.poisson_ratio = poisson_ratio;
    m.density = density;
    m.law = law;
    return m;
}

// The MaterialConfig of `spec` with ultimate deformation `u_ult` (m; unused by elastic).
// Throws Error(InvalidConfig) naming the option (--poisson-ratio, ...) for values the model
// format refuses (ν above 1/4 with breakable bonds, and so on).
MaterialConfig make_material(const MaterialSpec& spec, double u_ult);

// u* of `spec` (m), or the paper's value scaled with the spacing: u_paper · d / d_paper.
double resolve_u_ult(const MaterialSpec& spec, double u_paper, double d_paper, double d);

// Run length, time step, formulation, damping and output density.
struct RunControl {
    std::optional<std::int64_t> steps; // number of steps
    std::optional<double> duration;    // s: simulated time (absent with steps: builder default)
    std::optional<double> dt;          // s: solver.dt (absent: the builder's, or the solver's)
    std::int64_t frames = 20;          // field frames over the run (0: first and last only)
    ShearForm shear = ShearForm::Energy;
    DampingType damping = DampingType::None;
    double damping_alpha = 0.7; // 1: local damping coefficient
    double damping_c = 0;       // 1/s: viscous damping coefficient
};

// Fills config.solver and config.output from `run`: steps or duration (default_duration when
// neither is given), dt (run.dt, else default_dt), formulation, damping; frame_interval from
// the number of frames and the estimated step count; history and progress intervals so that a
// run has about 2,000 history rows and 1,000 progress lines. Refuses (Error InvalidConfig) a dt
// above the SC-18 stable limit. Call after materials and lattice are set.
void apply_run_control(ModelConfig& config, const RunControl& run, double default_duration,
                       std::optional<double> default_dt = std::nullopt);

// Stable time step of an SC-18 lattice of one material (s): d·sqrt(5ρ(1−2ν)/(3E))
// (docs/PHYSICS.md, Bloch analysis; valid for 0 ≤ ν ≤ 1/4).
double critical_dt_sc18(const MaterialConfig& material, double spacing);
// The smallest SC-18 critical step over the model's materials (s). For FCC-12 and random
// packings it is only an estimate (the solver measures the real limit).
double critical_dt_estimate(const ModelConfig& config);
// The time step the solver will use: solver.dt, else dt_safety × critical_dt_estimate (s).
double dt_estimate(const ModelConfig& config);
// Steps of the run at dt_estimate.
std::int64_t steps_estimate(const ModelConfig& config);

// One axis of a regular grid of sites: x_i = first + i·step, i = 0..n−1. The represented
// (cell) extent is [first − step/2, first + (n − ½)·step].
struct GridAxis {
    std::int64_t n = 0;
    double first = 0; // m
    double step = 0;  // m
    double last() const { return first + static_cast<double>(n - 1) * step; }
    double lo() const { return first - 0.5 * step; }
    double hi() const { return last() + 0.5 * step; }
    double extent() const { return static_cast<double>(n) * step; }
};

// n = max(min_sites, round((hi − lo) / step)) sites centred on (lo + hi) / 2.
GridAxis centred_axis(double lo, double hi, double step, std::int64_t min_sites = 1);

// The grid of a block of `size` (m, along x, y, z) at spacing d: centred_axis(0, size[k], d, 2)
// per axis (at least two layers). Refuses a size that is not a finite length > 0, naming
// `--size x|y|z` and the value.
std::array<GridAxis, 3> block_grid(const std::array<double, 3>& size, double d);

// The band of max(1, round(width / step)) consecutive sites of `axis` whose centre is nearest
// `center` (clamped to the axis), as bounds half-way between sites: {lo, hi} (m).
std::array<double, 2> band(const GridAxis& axis, double center, double width);

// Region helpers.
Region box_region(const Vec3& min, const Vec3& max);
Region face_region(int axis, int side, std::optional<double> depth = std::nullopt);
// A cylinder along `axis` through `center`.
Region cylinder_region(int axis, const Vec3& center, double radius);

BoundaryConfig fixed_boundary(const std::string& name, const Region& region,
                              std::array<bool, 3> components);
BoundaryConfig velocity_boundary(const std::string& name, const Region& region,
                                 const Vec3& velocity, std::array<bool, 3> components);

// Canonicalises the configuration (to_json → parse_model_config: throws ConfigError naming the
// JSON path if a builder produced something the format refuses) and checks the data against it
// (validate_model). Every builder ends with this.
void finish_model(BuiltModel& model);

// Number formatting for notes and messages: shortest round-trip decimal, and with a unit.
// g4: 4 significant digits, for notes and descriptions.
std::string num(double value);
std::string g4(double value);
// A value and its unit as a person reads it: with an engineering prefix for Pa, s, m, m/s, J,
// N, W and Hz (3.6e10 Pa → "36 GPa", 5.56e-4 s → "556 µs", 0.0396 m/s → "39.6 mm/s"; no prefix
// above the unit for s and m), else g4(value) + " " + unit. Files keep SI numbers.
std::string quantity(double value, const char* unit);
// "1 material", "2 materials".
std::string count(std::int64_t n, const char* singular, const char* plural);

// Text helpers for option strings: `split` keeps empty fields; `parse_double` reads a whole
// field as a finite number or throws Error(InvalidConfig) with "<what>: \"text\" is not a
// number".
std::vector<std::string> split(const std::string& text, char separator);
double parse_double(const std::string& text, const std::string& what);

// Throws Error(InvalidConfig, message): a builder option the builder cannot honour.
[[noreturn]] void refuse(const std::string& message);

} // namespace dlsm::builders
