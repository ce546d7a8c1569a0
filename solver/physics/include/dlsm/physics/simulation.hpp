#pragma once
// The DLSM step on one rank's particles (seed paper Figure 4(b), eqs. 2–6). No MPI and no
// files: communication goes through Comm and the Halo's field-named verbs; the driver
// (solver/driver) does output, checkpoints and run control.
//
// One step, t_n → t_{n+1} (collective):
//   1. forward_displacement   ghosts get u^n (and v when contacts need it)
//   2. strain pass            ε_i = sym(Σ Δu⊗x · A_i⁻¹) over intact bonds (least squares)
//                             (steps 2, 3 and 5 are skipped when every k_s = 0 and no shear
//                             law is set, ν = 0.25: the strain enters nothing then, and
//                             particles().strain is not allocated: update_strain()
//                             or strain_rows() compute it on demand)
//   3. forward_strain         ghosts get ε^n
//   4. bond pass              bond strain ε_b = ½(ε_i + ε_j); damage update (eqs. 7–11);
//                             normal force k_n(1 − D) u_n n (eq. 4); shear (eqs. 5–6):
//                             pairwise form: force k_s(1 − D) û_s;
//                             energy form:   τ_i = Σ ½ k_s(1 − D) sym(û_s ⊗ d), W_i = τ_i A_i⁻¹;
//                             broken bonds act as compression-only contacts
//   5. forward_shear_state    (energy form) ghosts get W^n, then F_i += Σ (W_i + W_j) d_ij
//   6. contacts               between never-bonded particles (cell list)
//   7. external forces        pressure, dashpots, gravity; reactions recorded; damping
//   8. integrate              v^{n+½} = v^{n−½} + F/m Δt (eq. 2); prescribed velocities;
//                             u^{n+1} = u^n + v^{n+½} Δt (eq. 3)
//   9. commit breaks          bonds broken this step leave the least-squares sets (A⁻¹ rebuilt)
//
// Passes 2, 4 and 5 also exist as structured SC-18 kernels (structured.cpp) that serve the
// particles whose bonds are lattice directions in canonical order; they give the general
// loops' bits (tests/solver/test_structured.cpp), except the energy-form τ of a particle with
// all 18 bonds intact (closed form, rounded differently; the class is the particle's own, so
// results still agree bit for bit on any ranks and threads).

#include <array>
#include <cstdint>
#include <functional>
#include <optional>
#include <span>
#include <string>
#include <unordered_map>
#include <vector>

#include "dlsm/model/model_config.hpp"
#include "dlsm/physics/comm.hpp"
#include "dlsm/physics/halo.hpp"
#include "dlsm/physics/local_model.hpp"
#include "dlsm/physics/reduce.hpp"
#include "dlsm/physics/state.hpp"

namespace dlsm::physics {

namespace sc {
struct SimdView;
// Which kernels an owned particle takes (Simulation::sc_class_; structured.cpp, "Classes").
// Every class but kGeneral has canonical SC-18 bond directions in canonical order with one bond
// material; kRegular … kMaskedRow also a valid A⁻¹, the regular ones every bond intact.
enum Class : std::uint8_t {
    kGeneral = 0,       // the general loops
    kCanonical = 1,     // the structured scalar kernel
    kRegular = 2,       // all 18 bonds, partners at the offsets bonds_.lattice.off: vector kernel
    kRegularScalar = 3, // all 18 bonds, some partner elsewhere: scalar, regular form (not assigned
                        // since kRegularRow takes such particles)
    kMasked = 4,        // some bonds absent or broken, partners at the offsets: masked vectors
    kRegularAlt = 5,    // kRegular with the partners at the other offset set (sc_alt_offsets_:
                        // the plane next to a cut, whose partners across it are ghosts)
    kMaskedAlt = 6,     // kMasked at the other offset set
    kRegularRow = 7,    // kRegular with the partners at its own offset set (Simulation::sc_set_:
                        // a body whose x-rows vary in length, a disc's, a tunnel's, whose
                        // partner offsets are constant along a row only)
    kMaskedRow = 8,     // kMasked at its own offset set
};
// kRegular, kRegularScalar, kRegularAlt and kRegularRow are "regular": all 18 bonds intact.
// The masked classes (4, 6, 8) also take particles some of whose bonds are broken: the class a
// particle of class c ≥ 2 takes once a bond broke (lsq_ok: its A⁻¹ is still valid), at the same
// offsets.
constexpr Class masked_class(std::uint8_t c, bool lsq_ok) {
    if (!lsq_ok || c == kRegularScalar)
        return kCanonical;
    if (c == kRegular || c == kMasked)
        return kMasked;
    if (c == kRegularAlt || c == kMaskedAlt)
        return kMaskedAlt;
    return kMaskedRow;
}
// An offset set of classes 7 and 8 (Simulation::sc_sets_): the partners' local index offsets of
// its particles (off[K], 0 where none of them has bond K) and their extremes.
struct OffsetSet {
    std::array<std::int64_t, 18> off{};
    std::uint32_t defined = 0; // bit K: some particle of the set has bond K
    std::int64_t min = 0, max = 0;
};
// One step of a structured pass's sweep over the owned particles (structured.cpp, "Plans"):
// `count` scalar-kernel particles from b (kScalar); one vector block from b whose lanes
// [first, lanes) are new (kBlock: its view and constants found when it runs); or `count`
// vector blocks b, b + lanes, … of lanes of class 2 (kPlain), 5 (kPlainAlt) or 7 (kPlainRow, at
// offset set `set`) with one A⁻¹ and one bond material, lanes [first, lanes) of the first new
// (first > 0 only when count = 1).
struct PlanEntry {
    enum Kind : std::uint8_t { kScalar, kBlock, kPlain, kPlainAlt, kPlainRow };
    std::uint32_t b = 0;
    std::uint16_t count = 0;
    std::uint8_t first = 0;
    Kind kind = kScalar;
    std::uint32_t set = 0; // kPlainRow: index into Simulation::sc_sets_
};
} // namespace sc

// What a bond pass computes besides the springs' forces (Simulation::bond_pass), fixed for the
// pass.
struct BondPassFlags {
    bool record = false;      // the history row's energies are summed
    bool linear = false;      // the linearised operator: no damage change, no contacts
    bool energy_form = false; // shear as W = τ A⁻¹ (ShearForm::Energy), not pair forces
    bool contacts = false;    // broken bonds act as compression-only contacts
    bool macro = false;       // macro-strain displacement jumps across periodic boundaries
    bool slip = false;        // friction slip of broken bonds (contacts with friction)
    bool virial = false;      // per-particle virial kept (virial_stress, particle_stress)
    // The common step: only the springs' forces (and contacts, energy_form as set).
    bool forces_only() const { return !record && !linear && !virial && !macro && !slip; }
};

// A boundary condition resolved to this rank's owned particles.
struct CompiledBoundary {
    BoundaryConfig config;
    std::vector<std::int32_t> particles; // owned local indices
    std::vector<double> area;            // m^2 per particle (Pressure, Viscous)
    std::vector<double> zp, zs;          // kg/s per particle: ρ c_p A, ρ c_s A (Viscous)
    Vec3 direction{};                    // unit load direction (Velocity with area/gauge)
    std::int64_t global_count = 0;
};

// Values of one history row, at t_n (assembled by history_row()).
struct HistoryRow {
    std::int64_t step = 0;
    double time = 0;
    std::vector<double> values; // in the order of history_columns()
};

struct TimeStepInfo {
    double dt = 0;       // s: the step used
    double critical = 0; // s: the stability limit Δt_crit
    std::string source;  // how Δt_crit was obtained
};

// Loops over fewer owned particles than this run on one thread: below it the cost of waking
// the thread team exceeds the work (a 1,000-particle step takes microseconds). Results do not
// depend on it (every loop writes only its own entries). Set before constructing a Simulation.
void set_min_threaded_particles(std::size_t n);
std::size_t min_threaded_particles();

// Structured kernels (structured.cpp): SC-18 particles whose bonds are lattice directions in
// canonical order run unrolled (and, inside the block, vector) kernels with the directions'
// zero components known at compile time. They store the general loops' bits (but for the
// regular form of τ, docs/PHYSICS.md), so this switch exists for the tests that check exactly
// that. On by default; set before constructing a Simulation.
void set_structured_kernels(bool on);

// The vector kernels that serve interior SC-18 particles (the structured kernels' "regular"
// class), one set per instruction set, all storing the same bits: "avx512" (8 lanes), "avx2"
// (4), "base" (2, the compiler's default set) and "none" (the scalar structured kernels).
// The default, "auto", is the best set this CPU runs; the DLSM_SIMD environment variable or this
// call choose another (std::invalid_argument naming the choices if this CPU or build lacks it).
void set_structured_simd(const std::string& name);
std::string structured_simd();                        // the set in use ("none" if none)
std::vector<std::string> structured_simd_available(); // the sets this CPU runs, best first

// One rank's dynamic state after `step` steps, as a checkpoint holds it (views; owned entries
// in local order, bond copies in CSR order): Simulation::restore's input. The bond states and
// damages come separately, chunk by chunk (restore_bond_states, restore_damage_n/_s).
struct RestartState {
    std::int64_t step = 0;
    std::span<const Vec3> u, v;      // m at t_step, m/s at t_step − Δt/2 (n_owned each)
    std::span<const Vec3> bond_slip; // m per bond copy; taken only if the run keeps slip
    // Contacts between never-bonded particles: per owned particle [offset[i], offset[i + 1]),
    // each partner named by global id and periodic image (the local index is this rank's).
    std::int64_t contacts_built_step = -1;
    std::span<const std::int64_t> contact_offset; // n_owned + 1 entries, or empty (no list)
    std::span<const std::int64_t> contact_partner;
    std::span<const std::array<std::int32_t, 3>> contact_image;
    std::span<const Vec3> contact_slip;
    std::span<const Vec3> contact_u_at_build;
};

// What the set-up keeps beyond what the step needs.
struct SetupOptions {
    // particles().x0 after construction. The step reads the reference positions only for the
    // contact search between never-bonded particles (solver.new_contacts, then always kept);
    // false frees them at the end of the set-up (x0 empty), before the time-step estimate.
    bool keep_reference_positions = true;
};

class Simulation {
public:
    // Collective. Derives the micro parameters, builds ghosts and bond copies, compiles the
    // boundary conditions, applies the initial conditions and chooses Δt: the user's (refused
    // with Error(Unstable) naming the limit if above Δt_crit) or dt_safety × Δt_crit. The model
    // is taken by value: pass it with std::move and its bond columns are released as soon as
    // the bond arrays are built (the set-up's memory peak).
    Simulation(const ModelConfig& config, LocalModel model, Comm& comm, SetupOptions options = {});

    // Collective. One step t_n → t_{n+1}. With `record`, the values of the history row at t_n
    // are kept for history_row().
    void step(bool record = false);

    // Collective: least-squares strain of the current displacement into particles().strain
    // (after the last step; allocates it in a normal-springs-only run, which does not keep it).
    void update_strain();
    // Whether the step keeps particles().strain (ε^n, ghosts included): not with normal springs
    // only (every k_s = 0, no shear law), where the strain enters nothing; output then computes
    // it row by row (prepare_strain_rows, strain_rows) instead of holding 48 bytes per particle.
    bool strain_stored() const { return !normal_only_; }
    // Collective: forwards the ghosts' displacement that strain_rows reads (after the last step).
    void prepare_strain_rows();
    // Local (threads, no communication): ε of owned particles [first, first + out.size()) at the
    // current displacement, bit for bit what update_strain() stores. Needs prepare_strain_rows()
    // since the last step; throws Error(Internal) for rows past the owned particles.
    void strain_rows(std::size_t first, std::span<Sym6> out) const;

    // Collective: the history row recorded by the last step(record = true).
    HistoryRow history_row();
    std::vector<std::string> history_columns() const;

    // Collective: global number of broken bonds (each bond counted once).
    std::int64_t broken_bonds();
    // Collective: kinetic energy with the velocities at t − Δt/2 (J).
    double kinetic_energy_half_step();

    // Collective: the virial stress Σ ½ F_b ⊗ d_b over bond copies divided by `volume`, at the
    // current displacement (Pa, symmetric part, Voigt). For tests and homogenisation.
    Sym6 virial_stress(double volume);
    // Collective: per owned particle, ½ Σ_b F_b ⊗ d_b / V_i at the current displacement (Pa,
    // symmetric part, Voigt): the particle's bond stress.
    std::vector<Sym6> particle_stress();

    // Collective: applies the linearised internal stiffness, out = K x (N) for owned entries,
    // no damage change, no contacts, no loads. Used by the stability estimate and tests.
    void apply_stiffness(const std::vector<Vec3>& x, std::vector<Vec3>& out);

    // Blow-up detection (the driver's, on every history row). runaway_energy(): J,
    // kRunawayFactor × (Σ E_i V_i + Σ m_i · v_max²), E_i the Young's modulus of particle i's
    // material, v_max the largest speed the model starts with or prescribes (initial conditions,
    // Velocity boundaries; gravity: |g| × the run's duration). A linear lattice holds that
    // much energy only at mean strains or speeds ~100× beyond these: a run that reaches it has
    // diverged. divergence(row): why the row shows a diverged run, "" if it does not: a
    // non-finite value in any column, or |kinetic| + |strain energy| > runaway_energy(). O(the
    // row's columns), no communication; the row's values are global exact reductions, the same
    // bits on every rank and rank count, so every rank decides alike at the same step.
    static constexpr double kRunawayFactor = 1e4;
    double runaway_energy() const { return runaway_energy_; }
    std::string divergence(const HistoryRow& row) const;

    const TimeStepInfo& time_step() const { return dt_info_; }
    double dt() const { return dt_info_.dt; }
    std::int64_t step_index() const { return step_; }
    double time() const { return double(step_) * dt_info_.dt; }

    const Particles& particles() const { return particles_; }
    Particles& particles() { return particles_; } // tests: impose displacements (owned entries)
    const Bonds& bonds() const { return bonds_; }
    const Contacts& contacts() const { return contacts_; }
    const std::vector<CompiledBoundary>& boundaries() const { return bcs_; }
    const ModelConfig& config() const { return config_; }
    const Halo& halo() const { return halo_; }
    Comm& comm() { return comm_; }
    double ghost_width() const { return ghost_width_; }
    // Owned particles the structured kernels take (0: the general loops do everything);
    // with cls 1 or 2 those of that class only (2: regular, the vector kernels' particles).
    std::size_t structured_particles(int cls = -1) const;

    // Restart from a checkpoint (local, no communication), before the first step: first the
    // bond copies' states (0 intact, 1 broken this step, 2 broken: Error(Internal) otherwise)
    // and damages, chunk by chunk from copy `first` (damages ignored where not stored: D ≡ 0),
    // then restore(): displacements, velocities, bond slip, the contact list (each partner
    // found among the owned and ghost entries by global id and image; Error(InvalidResult) if
    // it is not on this rank), the step counter, and the least-squares inverses and structured
    // classes rebuilt from the bond states.
    void restore_bond_states(std::size_t first, std::span<const std::int32_t> states);
    void restore_damage_n(std::size_t first, std::span<const double> damage);
    void restore_damage_s(std::size_t first, std::span<const double> damage);
    void restore(const RestartState& state);

    // Timers (s) per named region, accumulated over steps on this rank.
    struct Timers {
        double halo = 0, strain = 0, bonds = 0, shear = 0, contacts = 0, external = 0,
               integrate = 0, breaks = 0;
    };
    const Timers& timers() const { return timers_; }
    // Zeroes the timers (the driver does at the start of the step loop, so that they leave out
    // the set-up's power iteration).
    void reset_timers() { timers_ = Timers{}; }

private:
    // The set-up's steps, in the constructor's order: micro parameters (bonds_.params and the
    // flags they set); the owned particles taken from the model; the ghost layer (collective);
    // the model's bond columns checked; the bond rows with every partner resolved to its local
    // entry (lattice rows compacted); the model's bond columns released; the per-bond state
    // allocated; the least-squares inverses; the boundaries and initial conditions; the rest of the
    // model (and x0 unless kept) released; ε and W allocated.
    void derive_micro_parameters(const LocalModel& model);
    void take_owned_particles(LocalModel& model);
    void build_ghost_layer(const LocalModel& model);
    void take_bond_columns(LocalModel& model);
    void build_bond_rows(LocalModel& model);
    void release_model_bonds(LocalModel& model);
    void allocate_bond_state(const LocalModel& model);
    void build_least_squares();
    void release_setup(LocalModel& model, const SetupOptions& options);
    void allocate_strain_and_shear_state();

    void compute_forces(bool record, bool linear);
    void strain_pass();
    Sym6 strain_of(std::size_t i) const; // owned i, current u (the general loop's bits)
    BondPassFlags bond_pass_flags(bool record, bool linear) const;
    template <bool kShear, bool kForcesOnly> void bond_pass(const BondPassFlags& flags);
    void shear_force_pass();
    void external_forces(bool record);
    void integrate(bool record);
    void commit_breaks();
    void compile_boundaries();       // (owned particles' reference positions)
    void apply_initial_conditions(); // (owned u and v)
    void choose_time_step();
    double compute_runaway_energy(); // collective (after choose_time_step)
    double power_iteration_lambda(int iterations);
    void update_lsq(std::size_t i);
    void rebuild_least_squares(); // every owned particle's, from the bond states
    // W's skew parts (ShearWField): whether owned i's A⁻¹ is anisotropic (then K_i may be
    // non-zero); slots for every such particle and the particles next to one or to a ghost
    // (skew_near_), from scratch (set-up, restart) or for one particle whose A⁻¹ changed
    // (commit_breaks; renumbered after); and f_i += the skew parts' shear force of owned i.
    bool lsq_anisotropic(std::size_t i) const;
    void hold_skew_all();
    void hold_skew(std::size_t i);
    void add_skew_shear(std::size_t i);
    void prescribe_velocities(double t_half);
    void contact_pass(bool record);
    void search_contacts();
    // Structured kernels (structured.cpp): set-up (snaps SC-18 bond vectors to a·s and marks
    // the particles they may serve, from each copy's vector entry and material; then the
    // partners' lattice offsets, resolve(i, k) giving copy k's partner) and the three passes
    // over those particles only.
    void sc_setup(const PackedColumn<std::uint32_t>& dir_index,
                  const PackedColumn<std::uint32_t>& copy_type);
    void sc_find_offsets(const std::function<std::int32_t(std::size_t, std::size_t)>& resolve);
    void sc_classify();
    // The pass's sweep (whole_spans: the regular-form bond pass's, structured.cpp), rebuilt
    // after the classes changed or the vector kernels did.
    const std::vector<sc::PlanEntry>& sc_plan(bool whole_spans, int lanes);
    void sc_strain_pass();
    template <bool kShear>
    std::int64_t sc_bond_pass(bool linear, bool record); // returns the bond copies broken this step
    void sc_shear_pass();
    sc::SimdView sc_view(); // the arrays the vector kernels read and write
    sc::SimdView sc_alt_view(const sc::SimdView& view) const; // ... at the other offset set
    const sc::SimdView& sc_plain_view(const sc::PlanEntry& p, const sc::SimdView& view,
                                      const sc::SimdView& alt, sc::SimdView& local) const;
    // the view a block from b runs with (nullptr: it cannot), `local` and `off` its storage,
    // `masked`: some lane lacks a bond
    const sc::SimdView* sc_block_view(const sc::SimdView& view, std::size_t b, int lanes,
                                      sc::SimdView& local, std::array<std::int64_t, 18>& off,
                                      bool& masked) const;

    ModelConfig config_;
    Comm& comm_;
    Particles particles_;
    Bonds bonds_;
    Contacts contacts_;
    double contact_skin_ = 0; // m: search margin of the contact list
    Halo halo_;
    std::vector<CompiledBoundary> bcs_;
    // A⁻¹ entries by their bits (update_lsq), and commit_breaks' particles to update.
    struct LsqBitsHash {
        std::size_t operator()(const std::array<std::uint64_t, 6>& b) const {
            std::uint64_t h = 0x9E3779B97F4A7C15ull;
            for (std::uint64_t x : b)
                h = (h ^ x) * 0xBF58476D1CE4E5B9ull + (h >> 29);
            return static_cast<std::size_t>(h ^ (h >> 32));
        }
    };
    std::unordered_map<std::array<std::uint64_t, 6>, std::uint32_t, LsqBitsHash> lsq_entries_;
    std::vector<std::uint8_t> lsq_dirty_;
    std::vector<std::uint8_t> prescribed_;      // owned: 1 if a Fixed/Velocity boundary holds it
    std::vector<std::int32_t> prescribed_list_; // those particles, ascending
    std::vector<std::vector<std::int32_t>> probe_owner_; // per probe: {local index} or {}
    std::vector<std::int64_t> probe_gid_;
    Bounds bounds_;
    double spacing_ = 0;
    double ghost_width_ = 0;
    bool has_macro_ = false;
    bool need_ghost_v_ = false;   // friction needs the partners' velocities
    bool threaded_ = true;        // OpenMP loops on (n_owned ≥ min_threaded_particles())
    bool any_shear_law_ = false;  // some material has a shear damage law (else D_s ≡ 0)
    bool any_softening_ = false;  // some normal law softens (else an intact bond has D_n = 0)
    bool normal_only_ = false;    // every k_s = 0 (ν = 0.25) and no shear law: no strain pass
    bool breaks_pending_ = false; // bond_pass marked bonds kBrokenNow since the last commit
    bool sc_on_ = false;          // some owned particle takes the structured kernels
    // Owned, per particle: its sc::Class.
    std::vector<std::uint8_t> sc_class_;
    std::size_t sc_general_ = 0; // owned particles of class 0 (the general loops' work)
    // The passes' sweeps of sc_class_ (sc_plan): [0] without, [1] with whole spans, built for
    // sc_plan_lanes_ lanes (−1: to be rebuilt, once a class or an A⁻¹ changed: sc_classify,
    // commit_breaks).
    std::array<std::vector<sc::PlanEntry>, 2> sc_plans_;
    std::array<int, 2> sc_plan_lanes_{-1, -1};
    // Owned, bit i % 64 of word i / 64: i holds a skew slot, or some partner of its bond row
    // does or is a ghost (the structured particles whose shear force needs add_skew_shear).
    // Grows with the slots, never shrinks.
    std::vector<std::uint64_t> skew_near_;
    bool skew_renumber_ = false;
    // (per particle, class ≥ 1: the bonded directions and the bond material are bonds_.lattice's
    // mask and type; the partners' local offsets bonds_.lattice.off)
    std::array<BondGeometry, 18> sc_geom_{};        // canonical d = a·s and n = d/|d|
    std::array<double, 54> sc_d_{}, sc_n_{};        // the same d and n as plain [18][3] arrays
    std::int64_t sc_off_min_ = 0, sc_off_max_ = 0;  // extremes of bonds_.lattice.off
    std::array<std::int64_t, 18> sc_alt_offsets_{}; // the other offset set (classes 5 and 6)
    std::int64_t sc_alt_min_ = 0, sc_alt_max_ = 0;
    bool sc_alt_ = false; // sc_alt_offsets_ was found
    // Classes 7 and 8: owned, per particle, its offset set (an index into sc_sets_; valid only
    // for those classes). Consecutive particles share a set where their offsets agree (along an
    // x-row), so a set's particles run as vectors as classes 2 and 4 do. Built by sc_classify;
    // empty while no particle is class 7 or 8.
    std::vector<std::uint32_t> sc_set_;
    std::vector<sc::OffsetSet> sc_sets_;
    // Owned, per particle of class ≥ 2: bit K set if bond K is present and not kBroken (the
    // masked classes 4, 6 and 8 take particles with broken bonds: sc_classify, commit_breaks).
    // Empty while no such particle has a broken bond (then it is bonds_.lattice.mask).
    std::vector<std::uint32_t> sc_live_;
    bool sc_regular_ = false; // bonds_.lattice.off was found (then rows at the
                              // offsets are lattice rows: Bonds)
    TimeStepInfo dt_info_;
    double runaway_energy_ = 0; // J (runaway_energy())
    std::int64_t step_ = 0;
    std::int64_t broken_local_ = 0; // broken bond copies owned here (each bond twice globally)

    // Recorded at the last step(record = true).
    bool have_record_ = false;
    std::int64_t record_step_ = 0;
    // The kinetic and strain energies at t_n (J), summed exactly where the passes compute each
    // particle's term: one accumulator pair per thread, no per-particle terms kept.
    struct alignas(64) ThreadSums {
        ExactSum kinetic, strain;
    };
    std::vector<ThreadSums> rec_sums_;
    ThreadSums& thread_sums(); // the calling thread's (inside a pass's parallel region or not)
    std::vector<std::vector<double>> rec_reaction_; // per boundary: fx fy fz terms
    std::vector<std::vector<double>> rec_mean_u_;   // per boundary: ux uy uz terms
    std::vector<double> rec_probe_;                 // per probe: u^n and v at t_n (6 each)
    std::vector<Mat3> virial_;                      // owned, when measuring
    bool measure_virial_ = false;
    Timers timers_;
};

} // namespace dlsm::physics
