#pragma once
// The solver's data layout (structure of arrays, chosen in this one header).
//
// Ownership: every particle has exactly one owner rank. Local arrays hold the owned particles
// first, [0, n_owned), then ghosts, [n_owned, size()): copies of particles owned elsewhere (or
// periodic images of own particles) that owned particles' bonds and contacts reach. Only the
// halo code (halo.hpp) writes ghost entries. Per-particle state that only owned particles need
// (velocity, force, mass, boundary data) is sized n_owned.
//
// Bonds are stored from both ends (Cabana style): each owned particle keeps a copy of each of
// its bonds, sorted by partner global id. Both copies see the same inputs in the same order and
// reach the same state (damage, broken), so no atomics and no reverse communication are needed
// and every particle sums its forces in an order independent of ranks and threads.

#include <array>
#include <bit>
#include <cstdint>
#include <cstring>
#include <span>
#include <type_traits>
#include <vector>

#include "dlsm/model/model_config.hpp"
#include "dlsm/physics/damage_law.hpp"
#include "dlsm/physics/math.hpp"

namespace dlsm::physics {

using Image = std::array<std::int8_t, 3>; // periodic image shift, in periods per direction

// W = τ A⁻¹ of the energy shear form (N/m), per local particle (owned and ghosts), stored as its
// symmetric part S = ½(W + Wᵀ) and its skew part K = ½(W − Wᵀ) (math.hpp: sym_part, skew_part).
// S: 6 columns component-major (structure of arrays), Voigt component c of entry i at
// sym[c · stride + i], so the structured vector kernels load one component of consecutive
// entries with one contiguous load. K is zero unless A⁻¹ is anisotropic (τ is symmetric, and an
// isotropic A⁻¹ = a I makes τ A⁻¹ symmetric bit for bit: every interior particle of a lattice),
// so it is held for few entries: the owned particles marked `held` (their A⁻¹ was anisotropic
// at some time since the set-up: a superset, never shrunk) and every ghost (its owner decides),
// 3 values (K_yz, K_xz, K_xy) per slot, owned held entries first in index order, then the ghosts.
// An entry without a slot has K = 0. The step's passes rewrite S and K of every owned entry
// before they are read (the bond pass, then the halo), so slots may be renumbered between steps.
struct ShearWField {
    std::vector<double> sym; // S, component-major
    std::size_t stride = 0;  // entries (owned + ghosts)
    std::size_t n_owned = 0;
    std::vector<std::uint64_t> held;        // owned: bit i % 64 of word i / 64
    std::vector<std::uint32_t> held_before; // per word: held entries in the words before it
    std::size_t n_held = 0;
    std::vector<double> skew; // K, 3 per slot: n_held + ghosts slots

    std::size_t size() const { return stride; }
    bool empty() const { return stride == 0; }
    // n entries, n_owned of them owned, none held, all zero.
    void assign(std::size_t n, std::size_t owned) {
        sym.assign(6 * n, 0.0);
        stride = n;
        n_owned = owned;
        held.assign((owned + 63) / 64, 0);
        renumber();
    }
    bool is_held(std::size_t i) const { return (held[i >> 6] >> (i & 63)) & 1u; }
    // Marks owned entry i held (renumber() before the slots are used again).
    void hold(std::size_t i) { held[i >> 6] |= std::uint64_t(1) << (i & 63); }
    // Recounts the slots after hold(); every K value is zeroed (the next bond pass writes them).
    void renumber() {
        held_before.resize(held.size());
        std::uint32_t c = 0;
        for (std::size_t w = 0; w < held.size(); ++w) {
            held_before[w] = c;
            c += std::uint32_t(std::popcount(held[w]));
        }
        n_held = c;
        skew.assign(3 * (n_held + (stride - n_owned)), 0.0);
    }
    // K of entry i (3 values), or nullptr: K = 0.
    const double* skew_of(std::size_t i) const {
        if (i >= n_owned)
            return skew.data() + 3 * (n_held + (i - n_owned));
        const std::uint64_t word = held[i >> 6];
        const std::uint64_t bit = std::uint64_t(1) << (i & 63);
        if ((word & bit) == 0)
            return nullptr;
        return skew.data() +
               3 * (held_before[i >> 6] + std::size_t(std::popcount(word & (bit - 1))));
    }
    double* skew_of(std::size_t i) {
        return const_cast<double*>(static_cast<const ShearWField*>(this)->skew_of(i));
    }
    Sym6 sym_of(std::size_t i) const {
        Sym6 s;
        for (std::size_t c = 0; c < 6; ++c)
            s[c] = sym[c * stride + i];
        return s;
    }
    // Stores S and K of W; an owned entry without a slot keeps K = 0 (its A⁻¹ is isotropic, so
    // K is zero bit for bit: tests/solver/test_compact_storage.cpp).
    void set(std::size_t i, const Mat3& w) { set(i, sym_part(w), skew_part(w)); }
    void set(std::size_t i, const Sym6& s, const Vec3& k) {
        for (std::size_t c = 0; c < 6; ++c)
            sym[c * stride + i] = s[c];
        set_skew(i, k);
    }
    // K of entry i alone (dropped without a slot).
    void set_skew(std::size_t i, const Vec3& k) {
        if (double* p = skew_of(i)) {
            p[0] = k[0];
            p[1] = k[1];
            p[2] = k[2];
        }
    }
    Vec3 skew_value(std::size_t i) const {
        const double* p = skew_of(i);
        return p ? Vec3{p[0], p[1], p[2]} : Vec3{};
    }
    // W = S + K (diagnostics and tests; the passes use S and K apart).
    Mat3 get(std::size_t i) const { return from_parts(sym_of(i), skew_value(i)); }
};

// A per-particle value that is often the same for every entry (a lattice block's cell volume,
// mass and contact radius, a one-material model's material, a periodic image outside periodic
// runs): then held once, not per entry. `values` empty ⇔ every entry is `uniform`; writing an
// entry another value (other bits) expands it to per-entry values (once). T: trivially copyable,
// compared by its bytes (so −0 and +0 differ).
template <class T> struct UniformColumn {
    std::vector<T> values;
    T uniform{};
    std::size_t count = 0;

    std::size_t size() const { return count; }
    bool empty() const { return count == 0; }
    bool is_uniform() const { return values.empty(); }
    T operator[](std::size_t i) const { return values.empty() ? uniform : values[i]; }
    T max() const requires std::is_arithmetic_v<T> {
        T m = count > 0 ? (*this)[0] : T{};
        for (T x : values)
            m = x > m ? x : m;
        return m;
    }
    // Takes v over: one value if every entry has the same bits.
    void assign(std::vector<T>&& v) {
        count = v.size();
        uniform = count > 0 ? v[0] : T{};
        bool same = true;
        for (const T& x : v)
            same = same && same_bits(x, uniform);
        if (same) {
            std::vector<T>().swap(values);
        } else {
            values = std::move(v);
        }
    }
    // n entries; new ones are x.
    void resize(std::size_t n, T x) {
        if (values.empty()) {
            if (count == 0)
                uniform = x;
            if (n <= count || same_bits(x, uniform)) {
                count = n;
                return;
            }
            values.assign(count, uniform);
        }
        values.resize(n, x);
        count = n;
    }
    void set(std::size_t i, T x) {
        if (values.empty()) {
            if (same_bits(x, uniform))
                return;
            values.assign(count, uniform);
        }
        values[i] = x;
    }
    // Entries [first, first + out.size()).
    void copy_rows(std::size_t first, std::span<T> out) const {
        for (std::size_t k = 0; k < out.size(); ++k)
            out[k] = (*this)[first + k];
    }

private:
    // Bits, not values: -0.0 and +0.0 are different columns, a NaN equals itself.
    static bool same_bits(const T& a, const T& b) {
        return std::memcmp(&a, &b, sizeof(T)) == 0; // NOLINT(bugprone-suspicious-memory-comparison)
    }
};
using ScalarField = UniformColumn<double>;

struct Particles {
    std::size_t n_owned = 0;

    // Owned + ghost ------------------------------------------------------------------------
    std::vector<std::int64_t> gid;
    std::vector<Vec3> x0;       // m: reference position; ghosts: of this image (shifted);
                                // empty if the set-up was told not to keep it (SetupOptions)
    UniformColumn<Image> image; // periodic image of the copy (0 for owned particles)
    UniformColumn<std::int32_t> material;
    ScalarField radius;        // m: contact radius
    std::vector<Vec3> u;       // m: displacement at t          (ghosts: forwarded)
    std::vector<Sym6> strain;  // 1: least-squares strain at t  (ghosts: forwarded)
    ShearWField shear_w;       // N/m: W = τ A⁻¹ of the energy shear form (ghosts: forwarded;
                               // allocated only if uses_shear_w)
    bool uses_shear_w = false; // the energy shear form runs with some k_s ≠ 0
    std::vector<Vec3> v;       // m/s: velocity at t − Δt/2, leapfrog (ghosts: forwarded
                               // only when contacts need it)

    // Owned only ---------------------------------------------------------------------------
    std::vector<Vec3> f; // N: total force at t
    ScalarField mass;    // kg
    ScalarField volume;  // m^3
    // Inverse least-squares matrices (Σ x⊗x over intact bonds)⁻¹ (1/m^2), shared: A⁻¹ depends
    // only on a particle's intact bond vectors, so identical neighbourhoods (every interior
    // particle of a lattice) hold one entry. Entry 0 is "no valid inverse" (fewer than three
    // non-coplanar intact bonds; zeros). Entries are never removed.
    std::vector<std::uint32_t> lsq; // owned: entry of a_inv_table
    std::vector<Sym6> a_inv_table;
    bool lsq_ok(std::size_t i) const { return lsq[i] != 0; }
    const Sym6& a_inv(std::size_t i) const { return a_inv_table[lsq[i]]; }

    std::size_t size() const { return gid.size(); }
    std::size_t n_ghost() const { return size() - n_owned; }
};

// Per-bond-material micro parameters, derived once at set-up (micro_params.hpp).
struct BondParams {
    double kn = 0;          // N/m: normal spring stiffness
    double ks = 0;          // N/m: shear spring stiffness (may be < 0 for 0.25 < ν)
    DamageEvaluator normal; // normal law (deformation: u_n, tension only)
    DamageEvaluator shear;  // shear law (deformation: |û_s|); elastic if none
    bool has_shear_law = false;
    double friction = 0; // Coulomb coefficient of the contact this bond becomes
};

enum BondState : std::uint8_t {
    kIntact = 0,    // springs act; in the least-squares sets of both particles
    kBrokenNow = 1, // broke this step: springs off, still in the LS sets until the step ends
    kBroken = 2,    // springs off, out of the LS sets; a contact if contacts are enabled
};

// Reference geometry of one distinct bond vector: d and its unit vector n = (1/|d|) d, computed
// once with the operations the step used to repeat per bond (so the same bits).
struct BondGeometry {
    Vec3 d; // m: reference vector from the owner to the partner
    Vec3 n; // 1: d / |d|
};

// The reference vectors of the bond copies, deduplicated bit for bit: a lattice has few distinct
// vectors (they differ only by the rounding of the positions: 468 in a 50³ SC-18 block), so each
// copy stores a 4-byte index into a table that stays in cache instead of 24 bytes of its own, and
// the step needs no square root or division per bond. A random packing has about one entry per
// copy (52 bytes per copy then instead of 24).
struct BondVectors {
    std::vector<std::uint32_t> index; // per bond copy of an explicit row: entry in `table`
    std::vector<BondGeometry> table;  // distinct vectors, in order of first appearance
};

// Bond copies of the owned particles in CSR form: particle i owns copies [offset[i], offset[i+1]),
// and the per-copy state (state, damage_n, damage_s, macro_du, slip) is indexed by copy.
//
// A copy's partner, reference vector and material are stored for the explicit rows only: row i
// holds them at [explicit_start[i], explicit_start[i] + count_i) of partner, d.index and type
// (explicit_start empty: every row explicit at offset[i]). A lattice row (explicit_start[i] ==
// kLatticeRow: an SC-18 particle whose bonds are lattice directions in canonical order with one
// material and partners at the fixed local offsets, simulation.hpp's structured kernels) stores
// none of them: they are implied by lattice (copy s of the row is the s-th direction K set in
// lattice.mask[i], partner i + lattice.off[K], vector entry lattice.entry[K], material
// lattice.type[i]). A lattice interior particle thus keeps 18 bytes of bond data (its states)
// instead of 198. Read rows through row().
struct Bonds {
    static constexpr std::uint32_t kLatticeRow = 0xFFFFFFFFu;

    std::vector<std::uint32_t> offset;           // n_owned + 1
    UniformColumn<std::uint32_t> explicit_start; // owned: first explicit entry, or kLatticeRow (may
                                                 // be empty; one value for a block of lattice rows)
    std::vector<std::int32_t>
        partner;                     // explicit rows: local index of the other end (owned or ghost)
    BondVectors d;                   // m: reference vector from the owner to the partner
                                     // (index: explicit rows; table: every row's vectors)
    std::vector<std::uint16_t> type; // explicit rows: index into params
    struct Lattice {
        std::array<std::int64_t, 18> off{};    // partner local index − own, per direction K
        std::array<std::uint32_t, 18> entry{}; // d.table entry of direction K
        std::vector<std::uint32_t> mask;       // owned (structured rows): bit K set if bonded
        std::vector<std::uint16_t> type;       // owned (structured rows): the row's material
    } lattice;
    std::vector<std::uint8_t> state; // BondState
    std::vector<double> damage_n;    // normal-spring damage D, never decreases (empty: no
                                     // law softens, an intact bond has D = 0)
    std::vector<double> damage_s;    // shear-spring damage D_s, never decreases (empty: no
                                     // shear law anywhere, D_s ≡ 0)
    std::vector<Vec3> macro_du;      // m: macro-strain displacement jump (periodic); may be empty
    std::vector<Vec3> slip;          // m: tangential contact spring of broken bonds; may be empty
    std::vector<BondParams> params;

    std::size_t size() const { return offset.empty() ? 0 : offset.back(); }

    // Row i's partners, vector entries and materials, indexed by copy − offset[i]: views of the
    // explicit arrays, or of `scratch` filled from the lattice (a lattice row has ≤ 18 copies).
    struct Row {
        const std::int32_t* partner;
        const std::uint32_t* dir;
        const std::uint16_t* type;
    };
    struct RowScratch {
        std::array<std::int32_t, 18> partner;
        std::array<std::uint32_t, 18> dir;
        std::array<std::uint16_t, 18> type;
    };
    bool lattice_row(std::size_t i) const {
        return !explicit_start.empty() && explicit_start[i] == kLatticeRow;
    }
    Row row(std::size_t i, RowScratch& scratch) const {
        if (explicit_start.empty())
            return {partner.data() + offset[i], d.index.data() + offset[i],
                    type.data() + offset[i]};
        const std::uint32_t x = explicit_start[i];
        if (x != kLatticeRow)
            return {partner.data() + x, d.index.data() + x, type.data() + x};
        std::uint32_t m = lattice.mask[i];
        for (std::size_t s = 0; m != 0; ++s, m &= m - 1) {
            const int k = __builtin_ctz(m);
            scratch.partner[s] = std::int32_t(std::int64_t(i) + lattice.off[std::size_t(k)]);
            scratch.dir[s] = lattice.entry[std::size_t(k)];
            scratch.type[s] = lattice.type[i];
        }
        return {scratch.partner.data(), scratch.dir.data(), scratch.type.data()};
    }
};

// Contacts between particles that were never bonded, found through a cell list. Like bonds,
// each owned particle keeps its own copy of each contact, sorted by partner global id (and
// image), and only writes its own force.
struct Contacts {
    std::vector<std::uint32_t> offset; // n_owned + 1
    std::vector<std::int32_t> partner; // local index
    std::vector<std::int64_t> partner_gid;
    std::vector<Image> partner_image;
    std::vector<Vec3> slip;       // m: tangential spring (friction only)
    std::vector<Vec3> u_at_build; // m: owned displacements at the last search (n_owned)
    std::int64_t built_step = -1; // step of the last search; −1: never

    std::size_t size() const { return partner.size(); }
};

} // namespace dlsm::physics
