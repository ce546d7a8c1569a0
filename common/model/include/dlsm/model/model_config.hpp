#pragma once
// The model configuration (model.json), validated once at load. Units are SI throughout
// (m, kg, s, Pa, N); every field's unit is in its comment and in docs/FORMATS.md.
// Derived quantities (spring stiffnesses, time step) are not stored here: the solver derives
// them once at set-up from these inputs.

#include <array>
#include <cstdint>
#include <filesystem>
#include <limits>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json_fwd.hpp>

namespace dlsm {

using Vec3 = std::array<double, 3>;
// Symmetric 3×3 tensor in Voigt order xx, yy, zz, yz, xz, xy (tensor components, not
// engineering shear strains).
using Sym6 = std::array<double, 6>;

inline constexpr int kModelFormatVersion = 1;
inline constexpr double kInfinity = std::numeric_limits<double>::infinity();

// ---------------------------------------------------------------------------------------------
// Lattice
enum class LatticeType {
    SC18,   // simple cubic, 6 face neighbours at d and 12 edge neighbours at d√2 (default)
    FCC12,  // face-centred cubic, 12 nearest neighbours at d
    Random, // random packing, bonds between particles closer than `cutoff`
};
const char* to_string(LatticeType type);
// Every lattice type, in the order model.json's messages list them, each named by to_string()
// (model.json's name). The other enumerations with a to_string() have such a list too.
inline constexpr std::array kLatticeTypes{LatticeType::SC18, LatticeType::FCC12,
                                          LatticeType::Random};

struct LatticeConfig {
    LatticeType type = LatticeType::SC18;
    double spacing = 0; // m: nearest-neighbour distance d (SC-18: cube edge)
    double cutoff = 0;  // m: Random only; bond search radius (> spacing)
};

// ---------------------------------------------------------------------------------------------
// Domain: periodicity. Non-periodic directions are unbounded (free unless a boundary condition
// says otherwise).
struct DomainConfig {
    std::array<bool, 3> periodic{false, false, false};
    // Periodic box [box_min, box_max) in m. Required if any direction is periodic; its extent
    // along a periodic direction is the period.
    std::optional<Vec3> box_min;
    std::optional<Vec3> box_max;
    // Macroscopic strain carried across periodic boundaries (dimensionless, Voigt order): a
    // periodic image of particle j displaced by the period vector L has displacement
    // u_j + macro_strain · L. Zero by default.
    Sym6 macro_strain{};
};

// ---------------------------------------------------------------------------------------------
// Materials and micro-constitutive laws (seed paper eqs. 7–11).
enum class LawType {
    Elastic,   // never damages, never breaks
    Brittle,   // linear to u*, then broken (δ1 = δ2 = 1, K_red = 0)
    Bilinear,  // linear to δ1 u*, linear softening to zero at u* (δ2 = 1, K_red = 0)
    Trilinear, // eq. 10: hardening to δ1, to K_red δ2 at δ2, softening to zero at u*
    Nonlinear, // eq. 11 as reconstructed in docs/PHYSICS.md (β, default 0.3)
};
const char* to_string(LawType type);
inline constexpr std::array kLawTypes{LawType::Elastic, LawType::Brittle, LawType::Bilinear,
                                      LawType::Trilinear, LawType::Nonlinear};

struct DamageLaw {
    LawType type = LawType::Elastic;
    double u_ult = 0;  // m: ultimate deformation u* (not used by Elastic)
    double delta1 = 1; // 1: hardening point / u*     (Bilinear, Trilinear, Nonlinear)
    double delta2 = 1; // 1: softening point / u*     (Trilinear, Nonlinear)
    double k_red = 0;  // 1: secant stiffness at δ2 u* over k0 (Trilinear, Nonlinear)
    double beta = 0.3; // 1: blend factor of the Nonlinear law
};

struct MaterialConfig {
    std::string name;               // unique
    double youngs_modulus = 0;      // Pa, > 0
    double poisson_ratio = 0;       // 1, in the stable range (see docs/PHYSICS.md)
    double density = 0;             // kg/m^3, > 0
    DamageLaw normal;               // normal spring; damage in tension only
    std::optional<DamageLaw> shear; // shear spring's own law and u*; absent: shear damage
                                    // follows the normal spring's damage
    double friction = 0;            // 1: Coulomb coefficient of contacts (0 = frictionless)
};

// ---------------------------------------------------------------------------------------------
// Regions select particles by reference position (tolerance 1e-9 × spacing).
enum class RegionShape {
    All,      // every particle
    Box,      // min ≤ x ≤ max componentwise
    Cylinder, // distance to the axis line through `center` ≤ radius, axis_min ≤ x_axis ≤ axis_max
    Sphere, // |x − center| ≤ radius
    Face,   // within `depth` of one face of the particles' bounding box
};
const char* to_string(RegionShape shape);
inline constexpr std::array kRegionShapes{RegionShape::All, RegionShape::Box, RegionShape::Cylinder,
                                          RegionShape::Sphere, RegionShape::Face};

struct Region {
    RegionShape shape = RegionShape::All;
    Vec3 min{}, max{};            // m: Box corners
    Vec3 center{};                // m: Cylinder axis point / Sphere centre
    double radius = 0;            // m: Cylinder / Sphere
    int axis = 2;                 // Cylinder axis / Face normal axis: 0 = x, 1 = y, 2 = z
    double axis_min = -kInfinity; // m: Cylinder extent along its axis
    double axis_max = kInfinity;
    int side = -1;               // Face: −1 = the min face, +1 = the max face
    std::optional<double> depth; // m: Face thickness; default half the lattice spacing
};

// ---------------------------------------------------------------------------------------------
// Time histories: piecewise linear through (t[k], value[k]); constant value[0] before t[0]
// and value.back() after t.back().
struct TimeHistory {
    std::vector<double> t;     // s, strictly increasing, at least one point
    std::vector<double> value; // unit of the quantity (Pa for pressure)
};

enum class BoundaryType {
    Fixed,    // prescribed zero displacement and velocity in `components` (roller when one)
    Velocity, // prescribed velocity in `components` during [start, end); a platen when it
              // carries `area`/`gauge_length`
    Pressure, // surface pressure history → force P(t)·A_i along −normal on each particle
    Viscous, // Lysmer–Kuhlemeyer dashpots: −ρ c_p A v_n n − ρ c_s A v_t (non-reflecting face)
};
const char* to_string(BoundaryType type);
inline constexpr std::array kBoundaryTypes{BoundaryType::Fixed, BoundaryType::Velocity,
                                           BoundaryType::Pressure, BoundaryType::Viscous};

enum class AfterEnd {
    Free, // after `end` the particles move freely
    Hold, // after `end` the prescribed components keep zero velocity (held in place)
};

struct BoundaryConfig {
    std::string name; // unique; names the history columns of this boundary
    BoundaryType type = BoundaryType::Fixed;
    Region region;
    std::array<bool, 3> components{true, true, true}; // Fixed / Velocity
    Vec3 velocity{};                                  // m/s: Velocity
    double start = 0;                                 // s: Velocity active from
    double end = kInfinity;                           // s: Velocity active until
    AfterEnd after = AfterEnd::Free;
    Vec3 normal{};                           // 1: outward unit normal (Pressure, Viscous)
    TimeHistory pressure;                    // Pa vs s (Pressure)
    std::optional<double> area_per_particle; // m^2: default spacing² (SC-18), V^(2/3) otherwise
    std::optional<double> area;              // m^2: reaction stress = reaction force / area
    std::optional<double> gauge_length;      // m: strain = mean displacement / gauge_length
};

struct InitialCondition {
    Region region;
    Vec3 velocity{};     // m/s
    Vec3 displacement{}; // m
};

// ---------------------------------------------------------------------------------------------
// Solver control.
enum class ShearForm {
    Energy,   // default: forces derived from the shear-spring energy ½ k_s |û_s|² (conservative)
    Pairwise, // seed eq. 5 applied as a pair force k_s û_s (not conservative; see PHYSICS.md)
};
const char* to_string(ShearForm form);
inline constexpr std::array kShearForms{ShearForm::Energy, ShearForm::Pairwise};

enum class DampingType {
    None,    // default: wave and dynamic-fracture runs
    Local,   // non-viscous: F_k ← F_k − α |F_k| sign(v_k) (PFC/ESyS); quasi-static runs
    Viscous, // mass-proportional: F ← F − c m v
};
const char* to_string(DampingType type);
inline constexpr std::array kDampingTypes{DampingType::None, DampingType::Local,
                                          DampingType::Viscous};

struct SolverConfig {
    std::optional<double> dt;          // s: user time step (refused above the stable limit)
    double dt_safety = 0.5;            // 1: default dt = dt_safety × Δt_crit, in (0, 1)
    std::optional<std::int64_t> steps; // number of steps; exactly one of steps / duration
    std::optional<double> duration;    // s: simulated time
    ShearForm shear = ShearForm::Energy;
    DampingType damping = DampingType::None;
    double damping_alpha = 0.7;         // 1: Local damping coefficient, in [0, 1)
    double damping_c = 0;               // 1/s: Viscous damping coefficient, ≥ 0
    bool contacts = true;               // broken bonds act as compression-only contacts
    bool new_contacts = false;          // search contacts between never-bonded particles
    std::int64_t contact_interval = 10; // steps between contact searches
    Vec3 gravity{};                     // m/s^2: body acceleration
};

enum class Field { Displacement, Velocity, Strain, Damage };
const char* to_string(Field field);
inline constexpr std::array kFields{Field::Displacement, Field::Velocity, Field::Strain,
                                    Field::Damage};

struct ProbeConfig {
    std::string name; // unique; names history columns
    Vec3 position{};  // m: the particle nearest to this reference position is recorded
};

struct OutputConfig {
    std::int64_t frame_interval = 0; // steps between field frames; 0: first and last only
    std::vector<Field> fields{Field::Displacement, Field::Velocity, Field::Strain, Field::Damage};
    std::int64_t history_interval = 10;   // steps between history rows, ≥ 1
    std::int64_t progress_interval = 100; // steps between progress lines, ≥ 1
    std::int64_t checkpoint_interval = 0; // steps between checkpoints; 0: only on signal/end
    std::vector<ProbeConfig> probes;
};

struct ModelConfig {
    int version = kModelFormatVersion;
    std::string name;
    std::string description;
    LatticeConfig lattice;
    DomainConfig domain;
    std::vector<MaterialConfig> materials;
    std::vector<BoundaryConfig> boundaries;
    std::vector<InitialCondition> initial;
    SolverConfig solver;
    OutputConfig output;
};

// Largest Poisson's ratio accepted for a material whose bonds can break / cannot break
// (docs/PHYSICS.md, "Supported Poisson's ratios"). Up to 1/4 both springs are non-negative
// (k_s = 3E(1-4nu)/(alpha(1+nu)(1-2nu)) >= 0), so the lattice energy is a sum of non-negative
// terms and stable for every outline and bond set. Above 1/4 k_s < 0 and stability depends on
// the outline: intact blocks and discs stay bounded up to 0.35, but a block with 10 % of its
// particles removed at random diverges at nu = 0.26 (tests/solver/test_stability, "holed"): a
// particle with an incomplete bond shell moves against a negative shear spring. So elastic
// materials have the same limit as breakable ones.
inline constexpr double kMaxPoissonBreakable = 0.25;
inline constexpr double kMaxPoissonElastic = 0.25;

// Limits that protect the parser from hostile input.
inline constexpr std::size_t kMaxConfigBytes = 4u << 20; // model.json size cap
inline constexpr int kMaxConfigDepth = 16;

// Parses and validates a model configuration. Throws ConfigError naming the JSON path (for
// example "materials[1].poisson_ratio"), the value and what is allowed. Unknown keys are
// refused. Checks that need the particle data (regions selecting nothing, materials used by
// particles) are done by validate_model() in model_data.hpp.
ModelConfig parse_model_config(const nlohmann::json& json);
ModelConfig parse_model_config_text(const std::string& text); // also checks size and depth
ModelConfig load_model_config(const std::filesystem::path& model_json);

// Serialises a configuration to the canonical JSON form accepted by parse_model_config
// (parse(to_json(c)) == c).
nlohmann::json to_json(const ModelConfig& config);

// Number of steps the run takes (from `steps`, or duration / dt rounded up).
std::int64_t total_steps(const SolverConfig& solver, double dt);

} // namespace dlsm
