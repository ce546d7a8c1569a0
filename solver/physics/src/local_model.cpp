#include "dlsm/physics/local_model.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <unordered_map>

#include "dlsm/base/error.hpp"

namespace dlsm::physics {

Vec3 bond_vector(const Vec3& xa, const Vec3& xb, const DomainConfig& domain) {
    Vec3 d{xb[0] - xa[0], xb[1] - xa[1], xb[2] - xa[2]};
    for (int k = 0; k < 3; ++k) {
        if (!domain.periodic[k])
            continue;
        const double period = (*domain.box_max)[k] - (*domain.box_min)[k];
        d[k] -= period * std::nearbyint(d[k] / period);
    }
    return d;
}

double measure_alpha(const ModelData& data, const DomainConfig& domain) {
    const auto n = data.particles.size();
    std::unordered_map<std::int64_t, std::size_t> index;
    index.reserve(n);
    for (std::size_t i = 0; i < n; ++i)
        index.emplace(data.particles.id[i], i);
    std::vector<int> count(n, 0);
    std::vector<double> sum_l2(n, 0.0);
    for (const auto& pr : data.bonds.pairs) {
        const auto a = index.at(pr[0]);
        const auto b = index.at(pr[1]);
        const Vec3 d = bond_vector(data.particles.position[a], data.particles.position[b], domain);
        const double l2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
        ++count[a];
        ++count[b];
        sum_l2[a] += 0.5 * l2;
        sum_l2[b] += 0.5 * l2;
    }
    const int full = n ? *std::max_element(count.begin(), count.end()) : 0;
    // Particles with (nearly) full neighbourhoods stand for the bulk; in a random packing the
    // count varies, so take those within 80 % of the maximum.
    double num = 0, den = 0;
    for (std::size_t i = 0; i < n; ++i) {
        if (count[i] >= 0.8 * full) {
            num += sum_l2[i];
            den += data.particles.volume[i];
        }
    }
    if (!(den > 0)) {
        throw Error(ErrorCode::InvalidModel, "cannot measure the lattice coefficient: no bonds");
    }
    return num / den;
}

Subdomain make_subdomain(const ModelConfig& config, const Bounds& bounds,
                         const std::array<int, 3>& dims, const std::array<int, 3>& coords) {
    Subdomain sd;
    sd.dims = dims;
    sd.coords = coords;
    sd.periodic = config.domain.periodic;
    for (int k = 0; k < 3; ++k) {
        double lo, hi;
        if (sd.periodic[k]) {
            lo = (*config.domain.box_min)[k];
            hi = (*config.domain.box_max)[k];
            sd.period[k] = hi - lo;
            sd.box_lo[k] = lo;
        } else {
            lo = bounds.min[k];
            hi = bounds.max[k];
        }
        const double w = (hi - lo) / dims[k];
        double a = lo + w * coords[k];
        double b = coords[k] + 1 == dims[k] ? hi : lo + w * (coords[k] + 1);
        if (!sd.periodic[k]) {
            if (coords[k] == 0)
                a = -kInfinity;
            if (coords[k] + 1 == dims[k])
                b = kInfinity;
        }
        sd.lo[k] = a;
        sd.hi[k] = b;
    }
    return sd;
}

namespace {

bool inside(const Subdomain& sd, const Vec3& x) {
    for (int k = 0; k < 3; ++k) {
        if (x[k] < sd.lo[k] || x[k] >= sd.hi[k]) {
            // The last periodic cell owns positions that round onto box_max.
            if (!(sd.periodic[k] && sd.coords[k] + 1 == sd.dims[k] && x[k] == sd.hi[k])) {
                return false;
            }
        }
    }
    return true;
}

// Each particle's owner rank, by position (Error(InvalidModel) for a particle in no
// subdomain); `owned` gets each rank's particles in model order.
std::vector<int> assign_owners(const ParticleSet& ps, const Decomposition& out,
                               std::vector<std::vector<std::size_t>>& owned) {
    const int nranks = int(out.ranks.size());
    std::vector<int> owner(ps.size(), -1);
    owned.assign(std::size_t(nranks), {});
    for (std::size_t i = 0; i < ps.size(); ++i) {
        for (int r = 0; r < nranks; ++r) {
            if (inside(out.ranks[r].subdomain, ps.position[i])) {
                owner[i] = r;
                break;
            }
        }
        if (owner[i] < 0) {
            throw Error(ErrorCode::InvalidModel, "particle " + std::to_string(ps.id[i]) +
                                                     " lies in no subdomain (outside the box)");
        }
        owned[owner[i]].push_back(i);
    }
    return owner;
}

// Model index of a global id: a table when the ids are dense, else binary search.
class ModelIndex {
public:
    explicit ModelIndex(const ParticleSet& ps) {
        for (std::int64_t id : ps.id)
            max_id_ = std::max(max_id_, id);
        dense_ = max_id_ >= 0 && std::uint64_t(max_id_) < 2 * std::uint64_t(ps.size()) + 16;
        if (dense_) {
            table_.assign(std::size_t(max_id_) + 1, -1);
            for (std::size_t i = 0; i < ps.size(); ++i)
                table_[std::size_t(ps.id[i])] = std::int64_t(i);
        } else {
            sorted_.resize(ps.size());
            for (std::size_t i = 0; i < ps.size(); ++i)
                sorted_[i] = {ps.id[i], i};
            std::sort(sorted_.begin(), sorted_.end());
        }
    }
    // The index of `id`, the end of a bond to `other` (Error(InvalidModel) naming the bond if
    // the model has no such particle).
    std::size_t operator()(std::int64_t id, std::int64_t other) const {
        if (dense_) {
            if (id >= 0 && id <= max_id_ && table_[std::size_t(id)] >= 0)
                return std::size_t(table_[std::size_t(id)]);
        } else {
            const auto it = std::lower_bound(sorted_.begin(), sorted_.end(),
                                             std::pair<std::int64_t, std::size_t>{id, 0});
            if (it != sorted_.end() && it->first == id)
                return it->second;
        }
        throw Error(ErrorCode::InvalidModel, "bond (" + std::to_string(std::min(id, other)) + ", " +
                                                 std::to_string(std::max(id, other)) +
                                                 "): particle " + std::to_string(id) +
                                                 " is not in the model");
    }

private:
    std::int64_t max_id_ = -1;
    bool dense_ = false;
    std::vector<std::int64_t> table_;
    std::vector<std::pair<std::int64_t, std::size_t>> sorted_;
};

// Each rank's owned particles sorted by global id, and their columns copied into its model.
void take_owned_particles(const ParticleSet& ps, std::vector<std::vector<std::size_t>>& owned,
                          Decomposition& out) {
    for (std::size_t r = 0; r < owned.size(); ++r) {
        auto& list = owned[r];
        std::sort(list.begin(), list.end(),
                  [&](std::size_t a, std::size_t b) { return ps.id[a] < ps.id[b]; });
        LocalModel& m = out.ranks[r];
        for (std::size_t k = 0; k < list.size(); ++k) {
            const auto i = list[k];
            m.gid.push_back(ps.id[i]);
            m.x0.push_back(ps.position[i]);
            m.volume.push_back(ps.volume[i]);
            m.radius.push_back(ps.radius[i]);
            m.material.push_back(ps.material[i]);
        }
    }
}

// Each particle's bond copies in bond order (CSR over the model's particles): copy 2k is bond k
// from its end a, 2k + 1 from its end b (C: 4 bytes per copy below 2^32 copies, else 8). Then
// every rank's bond rows from its owned ends, canonical geometry (bond_vector of a < b, negated
// at b), sorted by partner, and the ghosts each rank needs.
template <class C>
void add_bond_rows(const ModelConfig& config, const ModelData& data, const ModelIndex& model_index,
                   const std::vector<int>& owner,
                   const std::vector<std::vector<std::size_t>>& owned, Decomposition& out) {
    const auto& ps = data.particles;
    const int nranks = int(out.ranks.size());
    const std::size_t nbonds = data.bonds.size();
    std::vector<std::uint64_t> first(ps.size() + 1, 0);
    for (std::size_t k = 0; k < nbonds; ++k) {
        const auto [a, b] = data.bonds.pairs[k];
        ++first[model_index(a, b) + 1];
        ++first[model_index(b, a) + 1];
    }
    for (std::size_t i = 0; i < ps.size(); ++i)
        first[i + 1] += first[i];
    std::vector<C> copies(2 * nbonds);
    {
        std::vector<std::uint64_t> fill(first.begin(), first.end() - 1);
        for (std::size_t k = 0; k < nbonds; ++k) {
            const auto [a, b] = data.bonds.pairs[k];
            copies[fill[model_index(a, b)]++] = C(2 * k);
            copies[fill[model_index(b, a)]++] = C(2 * k + 1);
        }
    }
    std::vector<LocalBond> list;
    for (int r = 0; r < nranks; ++r) {
        LocalModel& m = out.ranks[r];
        DirectionTable directions(m.directions);
        m.bond_offset.assign(owned[r].size() + 1, 0);
        std::size_t rank_copies = 0;
        for (std::size_t i : owned[r])
            rank_copies += std::size_t(first[i + 1] - first[i]);
        m.bond_partner_delta.reserve(rank_copies);
        m.bond_direction.reserve(rank_copies);
        m.bond_material.reserve(rank_copies);
        std::vector<std::array<std::int64_t, 2>> needs;
        for (std::size_t k = 0; k < owned[r].size(); ++k) {
            const std::size_t i = owned[r][k];
            list.clear();
            for (std::uint64_t c = first[i]; c < first[i + 1]; ++c) {
                const std::size_t bond = std::size_t(copies[c] / 2);
                const auto [a, b] = data.bonds.pairs[bond];
                const Vec3 d = bond_vector(ps.position[model_index(a, b)],
                                           ps.position[model_index(b, a)], config.domain);
                const auto mat = data.bonds.material[bond];
                if (copies[c] % 2 == 0) {
                    list.push_back({b, d, mat});
                } else {
                    list.push_back({a, Vec3{-d[0], -d[1], -d[2]}, mat});
                }
            }
            std::sort(list.begin(), list.end(), [](const LocalBond& x, const LocalBond& y) {
                return x.partner_gid < y.partner_gid;
            });
            m.bond_offset[k + 1] = m.bond_offset[k] + static_cast<std::uint32_t>(list.size());
            for (const LocalBond& lb : list) {
                m.append_partner(m.gid[k], lb.partner_gid, m.bond_offset, m.gid, rank_copies);
                m.bond_direction.push_back(directions.index_of(lb.d));
                if (lb.material < 0 || lb.material > 65535) {
                    throw Error(ErrorCode::InvalidModel,
                                "bond (" + std::to_string(ps.id[i]) + ", " +
                                    std::to_string(lb.partner_gid) + "): bond material " +
                                    std::to_string(lb.material) + " is not in 0 .. 65535");
                }
                m.bond_material.push_back(static_cast<std::uint16_t>(lb.material));
                const int o = owner[model_index(lb.partner_gid, ps.id[i])];
                if (o != r)
                    needs.push_back({lb.partner_gid, o});
            }
        }
        std::sort(needs.begin(), needs.end());
        needs.erase(std::unique(needs.begin(), needs.end()), needs.end());
        out.ghost_needs[r] = std::move(needs);
    }
}

} // namespace

Decomposition cut_model(const ModelConfig& config, const ModelData& data,
                        const std::array<int, 3>& dims) {
    const auto& ps = data.particles;
    const int nranks = dims[0] * dims[1] * dims[2];
    Decomposition out;
    out.ranks.resize(nranks);
    out.ghost_needs.resize(nranks);
    const Bounds bounds = bounds_of(ps);
    const double alpha =
        config.lattice.type == LatticeType::Random ? measure_alpha(data, config.domain) : 0.0;
    for (int r = 0; r < nranks; ++r) {
        LocalModel& m = out.ranks[r];
        const std::array<int, 3> c{r % dims[0], (r / dims[0]) % dims[1], r / (dims[0] * dims[1])};
        m.global_bounds = bounds;
        m.subdomain = make_subdomain(config, bounds, dims, c);
        m.global_particles = static_cast<std::int64_t>(ps.size());
        m.global_bonds = static_cast<std::int64_t>(data.bonds.size());
        m.measured_alpha = alpha;
    }
    std::vector<std::vector<std::size_t>> owned;
    const std::vector<int> owner = assign_owners(ps, out, owned);
    const ModelIndex model_index(ps);
    take_owned_particles(ps, owned, out);
    if (2 * data.bonds.size() <= std::numeric_limits<std::uint32_t>::max()) {
        add_bond_rows<std::uint32_t>(config, data, model_index, owner, owned, out);
    } else {
        add_bond_rows<std::uint64_t>(config, data, model_index, owner, owned, out);
    }
    return out;
}

LocalModel make_local_model(const ModelConfig& config, const ModelData& data,
                            const std::array<int, 3>& dims, const std::array<int, 3>& coords) {
    auto cut = cut_model(config, data, dims);
    return std::move(cut.ranks[grid_rank(coords, dims)]);
}

std::array<int, 3> choose_grid(int nranks, const Bounds& bounds, const DomainConfig& domain,
                               double ghost_width) {
    if (nranks < 1)
        throw Error(ErrorCode::InvalidConfig, "the number of ranks must be >= 1");
    Vec3 extent{};
    for (int k = 0; k < 3; ++k) {
        extent[k] = domain.periodic[k] ? (*domain.box_max)[k] - (*domain.box_min)[k]
                                       : bounds.max[k] - bounds.min[k];
        extent[k] = std::max(extent[k], ghost_width);
    }
    // Ties go to the grid with the most cuts along z, then y: lattice particles are numbered x
    // fastest, so a cut across x breaks every row into two runs, each ending next to the cut in
    // the scalar kernels (partners are ghosts there) and in an overlapping vector block; a cut
    // across z leaves whole planes, which run faster (bench/README.md, "Figures quoted from
    // the code").
    std::array<int, 3> best{1, 1, nranks};
    double best_cost = kInfinity;
    for (int nz = nranks; nz >= 1; --nz) {
        if (nranks % nz)
            continue;
        for (int ny = nranks / nz; ny >= 1; --ny) {
            if ((nranks / nz) % ny)
                continue;
            const int nx = nranks / nz / ny;
            const std::array<int, 3> n{nx, ny, nz};
            // Total ghost volume ∝ the total area of the cuts: (n_k − 1) cross-sections along
            // each direction, n_k when periodic (the wrap-around cut).
            double cost = 0;
            for (int k = 0; k < 3; ++k) {
                const int a = (k + 1) % 3, b = (k + 2) % 3;
                const int cuts = domain.periodic[k] ? n[k] : n[k] - 1;
                cost += double(cuts) * extent[a] * extent[b];
            }
            if (cost < best_cost * (1 - 1e-12)) {
                best_cost = cost;
                best = n;
            }
        }
    }
    return best;
}

LocalModel make_serial_model(const ModelConfig& config, const ModelData& data) {
    return make_local_model(config, data, {1, 1, 1}, {0, 0, 0});
}

} // namespace dlsm::physics
