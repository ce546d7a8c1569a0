#pragma once
// What one rank is given to simulate: its owned particles and their bonds (each bond from the
// owned end), plus the global facts the physics needs (bounds for Face regions, the periodic
// box, the lattice coefficient). The serial path builds it from the whole model
// (make_serial_model); the parallel layer's domain cutter builds one per rank.

#include <algorithm>
#include <cstdint>
#include <cstring>
#include <limits>
#include <unordered_map>
#include <vector>

#include "dlsm/model/model_config.hpp"
#include "dlsm/model/model_data.hpp"
#include "dlsm/physics/halo.hpp"
#include "dlsm/physics/packed_column.hpp"

namespace dlsm::physics {

struct LocalBond {
    std::int64_t partner_gid = 0;
    Vec3 d{}; // m: reference vector owner → partner (minimum image when periodic)
    std::int32_t material = 0;
};

struct LocalModel {
    // Owned particles, global id ascending.
    std::vector<std::int64_t> gid;
    std::vector<Vec3> x0;       // m
    std::vector<double> volume; // m^3
    std::vector<double> radius; // m
    std::vector<std::int32_t> material;
    // Bonds of owned particle i: entries bond_offset[i] .. bond_offset[i+1] of the three bond
    // columns, partner gid ascending (columns, not LocalBond records; the Simulation releases
    // them once it has its own arrays).
    // The partner's global id is held in one of two forms: bond_partner, or, when every copy's
    // difference to its owner's id fits 32 bits (any lattice), bond_partner_delta (bond_partner
    // empty then: what cut_model and the partition reader make whenever they can). Directions and
    // materials are packed columns (one value for all, 16 bits, or 32: packed_column.hpp): a
    // one-material lattice block holds 2 bytes of direction and none of material per copy.
    std::vector<std::uint32_t> bond_offset;
    std::vector<std::int64_t> bond_partner;        // global id of the partner
    PackedColumn<std::int32_t> bond_partner_delta; // partner id − owner id
    PackedColumn<std::uint32_t> bond_direction;    // entry of `directions`
    PackedColumn<std::uint32_t> bond_material;     // index into the materials, ≤ 65535
    // m: the distinct reference vectors owner → partner (minimum image), bit for bit, in order
    // of first appearance (DirectionTable): a lattice has a few hundred.
    std::vector<Vec3> directions;

    Vec3 bond_vector(std::size_t k) const { return directions[bond_direction[k]]; }

    // Appends the next copy's partner (global id `partner`, owned by the particle `owner_id`):
    // as the difference while every one so far fits 32 bits, else as the ids, the differences so
    // far converted once — copy j's owner is owner_ids[r] for offset[r] <= j < offset[r + 1]
    // (the rows up to this copy's complete). `expected` copies in all (a capacity hint).
    template <class Offsets, class Ids>
    void append_partner(std::int64_t owner_id, std::int64_t partner, const Offsets& offset,
                        const Ids& owner_ids, std::size_t expected) {
        if (bond_partner.empty()) {
            std::int64_t d = 0;
            if (!__builtin_sub_overflow(partner, owner_id, &d) &&
                d >= std::numeric_limits<std::int32_t>::min() &&
                d <= std::numeric_limits<std::int32_t>::max()) {
                bond_partner_delta.push_back(std::int32_t(d));
                return;
            }
            std::vector<std::int64_t> ids;
            ids.reserve(std::max(expected, bond_partner_delta.size() + 1));
            for (std::size_t j = 0, r = 0; j < bond_partner_delta.size(); ++j) {
                while (j >= std::size_t(offset[r + 1]))
                    ++r;
                ids.push_back(owner_ids[r] + bond_partner_delta[j]);
            }
            bond_partner_delta = PackedColumn<std::int32_t>{};
            bond_partner = std::move(ids);
        }
        bond_partner.push_back(partner);
    }

    Bounds global_bounds; // of all reference positions (Face regions)
    Subdomain subdomain;
    std::int64_t global_particles = 0;
    std::int64_t global_bonds = 0;
    // Lattice coefficient α = Σl²/V of the bulk (1/m), measured from the whole model for random
    // packings (0: use the lattice's closed form).
    double measured_alpha = 0;
};

// Deduplicates bond vectors by their bit patterns: index_of(d) is the entry of d in the table,
// appended on first sight.
class DirectionTable {
public:
    explicit DirectionTable(std::vector<Vec3>& table) : table_(table) {
        for (std::size_t t = 0; t < table_.size(); ++t)
            index_.emplace(bits_of(table_[t]), std::uint32_t(t));
    }
    std::uint32_t index_of(const Vec3& d) {
        auto [at, inserted] = index_.try_emplace(bits_of(d), std::uint32_t(table_.size()));
        if (inserted)
            table_.push_back(d);
        return at->second;
    }

private:
    struct Bits {
        std::uint64_t c[3];
        bool operator==(const Bits& o) const {
            return c[0] == o.c[0] && c[1] == o.c[1] && c[2] == o.c[2];
        }
    };
    struct BitsHash {
        std::size_t operator()(const Bits& v) const {
            std::uint64_t h = v.c[0] * 0x9E3779B97F4A7C15ull;
            h = (h ^ (h >> 29) ^ v.c[1]) * 0xBF58476D1CE4E5B9ull;
            h = (h ^ (h >> 31) ^ v.c[2]) * 0x94D049BB133111EBull;
            return static_cast<std::size_t>(h ^ (h >> 32));
        }
    };
    static Bits bits_of(const Vec3& d) {
        Bits b;
        std::memcpy(b.c, d.data(), sizeof b.c);
        return b;
    }
    std::vector<Vec3>& table_;
    std::unordered_map<Bits, std::uint32_t, BitsHash> index_;
};

// The canonical reference vector of bond (a, b), a < b: x_b − x_a, wrapped to the minimum image
// along periodic directions. The copy at b stores its exact negation, so both copies of a bond
// see the same geometry bit for bit whoever computes them.
Vec3 bond_vector(const Vec3& xa, const Vec3& xb, const DomainConfig& domain);

// α = Σ_interior ½ Σ_j l_ij² / Σ_interior V_i over particles that have the model's maximum bond
// count (1/m). Used for random packings.
double measure_alpha(const ModelData& data, const DomainConfig& domain);

// The periodic box and process grid for `dims` ranks along each direction, subdomains cut at
// equal widths of the bounding box (or periodic box).
Subdomain make_subdomain(const ModelConfig& config, const Bounds& bounds,
                         const std::array<int, 3>& dims, const std::array<int, 3>& coords);

// Every particle owned by one rank.
LocalModel make_serial_model(const ModelConfig& config, const ModelData& data);

// The domain cutter: the owned part of every rank of grid `dims` (rank = grid_rank(coords)),
// in one pass over the model. A particle belongs to the subdomain holding its reference
// position. `ghost_needs[r]` lists (global id, owner rank) of the bond partners rank r does not
// own, ascending by id.
struct Decomposition {
    std::vector<LocalModel> ranks;
    std::vector<std::vector<std::array<std::int64_t, 2>>> ghost_needs;
};
Decomposition cut_model(const ModelConfig& config, const ModelData& data,
                        const std::array<int, 3>& dims);

// The owned part of one rank (tests; the solver uses cut_model via the partition files).
LocalModel make_local_model(const ModelConfig& config, const ModelData& data,
                            const std::array<int, 3>& dims, const std::array<int, 3>& coords);

// The process grid npx × npy × npz = nranks that minimises the total ghost-layer volume, i.e.
// the total area of the cuts through the bounding box (periodic directions count their
// wrap-around cut); ties prefer more cuts along x, then y. Throws Error(InvalidConfig) for nranks
// < 1.
std::array<int, 3> choose_grid(int nranks, const Bounds& bounds, const DomainConfig& domain,
                               double ghost_width);

} // namespace dlsm::physics
