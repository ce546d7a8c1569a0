// Model consistency checks and the model folder (model_data.hpp).
//
// validate_model() runs in O(N log N + M log N) time at worst (O(N + M) when the ids are a
// permutation of 0..N−1, as the lattice builders make them) and O(N + M) extra memory, so it
// can check models of millions of particles. Every message names the file, the dataset (or JSON
// path), the index and the value; the first offending entry in row order is reported.
#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <optional>
#include <string>
#include <system_error>
#include <vector>

#include <nlohmann/json.hpp>

#include "dlsm/base/atomic_file.hpp"
#include "dlsm/base/error.hpp"
#include "dlsm/model/model_data.hpp"

namespace dlsm {

namespace fs = std::filesystem;

namespace {

constexpr std::size_t kNoRow = std::numeric_limits<std::size_t>::max();
const char* const kAxisName[3] = {"x", "y", "z"};

// Shortest decimal form that reads back to the same double.
std::string num(double value) {
    char buffer[64];
    const auto result = std::to_chars(buffer, buffer + sizeof buffer, value);
    return std::string(buffer, result.ptr);
}

std::string vec(const Vec3& v) {
    return "(" + num(v[0]) + ", " + num(v[1]) + ", " + num(v[2]) + ")";
}

std::string pair_string(const std::array<std::int64_t, 2>& p) {
    return "(" + std::to_string(p[0]) + ", " + std::to_string(p[1]) + ")";
}

[[noreturn]] void fail_data(const std::string& message) {
    throw Error(ErrorCode::InvalidModel, std::string(kParticlesH5) + ": " + message);
}

[[noreturn]] void fail_config(const std::string& message) {
    throw Error(ErrorCode::InvalidModel, std::string(kModelJson) + ": " + message);
}

std::string describe(const Region& r) {
    std::string s = std::string("region ") + to_string(r.shape);
    switch (r.shape) {
    case RegionShape::All:
        break;
    case RegionShape::Box:
        s += " min " + vec(r.min) + " max " + vec(r.max);
        break;
    case RegionShape::Cylinder:
        s += " center " + vec(r.center) + " radius " + num(r.radius) + " axis " +
             kAxisName[std::clamp(r.axis, 0, 2)] + " from " + num(r.axis_min) + " to " +
             num(r.axis_max);
        break;
    case RegionShape::Sphere:
        s += " center " + vec(r.center) + " radius " + num(r.radius);
        break;
    case RegionShape::Face:
        s += std::string(r.side < 0 ? " min " : " max ") + kAxisName[std::clamp(r.axis, 0, 2)] +
             (r.depth ? " depth " + num(*r.depth) : std::string(" depth spacing/2"));
        break;
    }
    return s;
}

// Global id → row of the particle arrays.
class IdIndex {
public:
    explicit IdIndex(const std::vector<std::int64_t>& ids) {
        const std::size_t n = ids.size();
        for (std::size_t row = 0; row < n; ++row) {
            if (ids[row] < 0) {
                fail_data("/particles/id[" + std::to_string(row) +
                          "] = " + std::to_string(ids[row]) + " is negative");
            }
        }
        // Dense ids (a permutation of 0..N−1): a direct table, O(N).
        dense_.assign(n, kNoRow);
        bool dense = true;
        for (std::size_t row = 0; row < n && dense; ++row) {
            const auto id = static_cast<std::uint64_t>(ids[row]);
            if (id >= n) {
                dense = false;
            } else if (dense_[id] != kNoRow) {
                duplicate(ids[row], dense_[id], row);
            } else {
                dense_[id] = row;
            }
        }
        if (dense)
            return;
        dense_.clear();
        dense_.shrink_to_fit();

        // General ids: (id, row) sorted, O(N log N), and a directory of N buckets of equal
        // id width over [lo, hi] pointing into the sorted ids, so that a lookup searches one
        // bucket (O(1) for evenly spread ids, O(log N) at worst) instead of all N ids.
        std::vector<std::pair<std::int64_t, std::size_t>> by_id(n);
        for (std::size_t row = 0; row < n; ++row)
            by_id[row] = {ids[row], row};
        std::sort(by_id.begin(), by_id.end());
        // Report the duplicate whose second occurrence comes first in row order.
        std::size_t best_first = kNoRow, best_second = kNoRow;
        for (std::size_t k = 1; k < n; ++k) {
            if (by_id[k].first == by_id[k - 1].first && by_id[k].second < best_second) {
                best_first = by_id[k - 1].second;
                best_second = by_id[k].second;
            }
        }
        if (best_second != kNoRow)
            duplicate(ids[best_first], best_first, best_second);
        sorted_.resize(n);
        order_.resize(n);
        for (std::size_t k = 0; k < n; ++k) {
            sorted_[k] = by_id[k].first;
            order_[k] = by_id[k].second;
        }
        decltype(by_id)().swap(by_id);                     // (`= {}` would keep the capacity)
        lo_ = static_cast<std::uint64_t>(sorted_.front()); // n > 0: n == 0 is dense
        const std::uint64_t span = static_cast<std::uint64_t>(sorted_.back()) - lo_;
        width_ = span / n + 1;
        bucket_start_.assign(n + 1, n);
        std::size_t next = 0; // first bucket whose start is not set yet
        for (std::size_t k = 0; k < n; ++k) {
            const std::size_t b = bucket_of(sorted_[k]);
            while (next <= b)
                bucket_start_[next++] = k;
        }
    }

    // Row of `id`, or kNoRow when no particle has it.
    std::size_t row(std::int64_t id) const {
        if (id < 0)
            return kNoRow;
        if (!dense_.empty()) {
            return static_cast<std::uint64_t>(id) < dense_.size()
                       ? dense_[static_cast<std::size_t>(id)]
                       : kNoRow;
        }
        if (sorted_.empty() || id < sorted_.front() || id > sorted_.back())
            return kNoRow;
        const std::size_t b = bucket_of(id);
        const auto first = sorted_.begin() + static_cast<std::ptrdiff_t>(bucket_start_[b]);
        const auto last = sorted_.begin() + static_cast<std::ptrdiff_t>(bucket_start_[b + 1]);
        const auto it = std::lower_bound(first, last, id);
        if (it == last || *it != id)
            return kNoRow;
        return order_[static_cast<std::size_t>(it - sorted_.begin())];
    }

private:
    [[noreturn]] static void duplicate(std::int64_t id, std::size_t first, std::size_t second) {
        fail_data("/particles/id: duplicate id " + std::to_string(id) + " at rows " +
                  std::to_string(first) + " and " + std::to_string(second));
    }

    // Bucket of an id in [lo_, hi]: < n.
    std::size_t bucket_of(std::int64_t id) const {
        return static_cast<std::size_t>((static_cast<std::uint64_t>(id) - lo_) / width_);
    }

    std::vector<std::size_t> dense_;        // dense ids: row of each id
    std::vector<std::int64_t> sorted_;      // general ids: ascending
    std::vector<std::size_t> order_;        // general ids: row of sorted_[k]
    std::vector<std::size_t> bucket_start_; // first k of each bucket; [n] = n
    std::uint64_t lo_ = 0;
    std::uint64_t width_ = 1;
};

void check_lengths(const ModelData& data) {
    const ParticleSet& p = data.particles;
    auto check = [](std::size_t size, const char* name, std::size_t expected, const char* like) {
        if (size != expected) {
            fail_data(std::string(name) + " has " + std::to_string(size) + " rows, " + like +
                      " has " + std::to_string(expected));
        }
    };
    check(p.position.size(), "/particles/position", p.size(), "/particles/id");
    check(p.volume.size(), "/particles/volume", p.size(), "/particles/id");
    check(p.radius.size(), "/particles/radius", p.size(), "/particles/id");
    check(p.material.size(), "/particles/material", p.size(), "/particles/id");
    check(data.bonds.material.size(), "/bonds/material", data.bonds.size(), "/bonds/pairs");
}

void check_particle_values(const ModelConfig& config, const ParticleSet& p) {
    const std::size_t nmat = config.materials.size();
    // Messages are built only on failure: this loop runs over millions of rows.
    auto at = [](const char* dataset, std::size_t k) {
        return std::string(dataset) + "[" + std::to_string(k) + "] = ";
    };
    for (std::size_t k = 0; k < p.size(); ++k) {
        const Vec3& x = p.position[k];
        if (!std::isfinite(x[0]) || !std::isfinite(x[1]) || !std::isfinite(x[2])) {
            fail_data(at("/particles/position", k) + vec(x) + " is not finite");
        }
        if (!(std::isfinite(p.volume[k]) && p.volume[k] > 0)) {
            fail_data(at("/particles/volume", k) + num(p.volume[k]) +
                      " m^3 is not a finite value > 0");
        }
        if (!(std::isfinite(p.radius[k]) && p.radius[k] > 0)) {
            fail_data(at("/particles/radius", k) + num(p.radius[k]) +
                      " m is not a finite value > 0");
        }
        if (p.material[k] < 0 || static_cast<std::size_t>(p.material[k]) >= nmat) {
            fail_data(at("/particles/material", k) + std::to_string(p.material[k]) +
                      " is out of range: model.json defines " + std::to_string(nmat) +
                      " materials");
        }
    }
}

void check_bond_values(const ModelConfig& config, const BondSet& b, const IdIndex& index) {
    const std::size_t nmat = config.materials.size();
    auto at = [&](std::size_t k) {
        return "/bonds/pairs[" + std::to_string(k) + "] = " + pair_string(b.pairs[k]);
    };
    for (std::size_t k = 0; k < b.size(); ++k) {
        const auto& p = b.pairs[k];
        if (p[0] == p[1])
            fail_data(at(k) + " is a self-bond");
        if (p[0] > p[1])
            fail_data(at(k) + " is not ordered (a < b required)");
        for (const std::int64_t id : p) {
            if (index.row(id) == kNoRow) {
                fail_data(at(k) + " refers to particle id " + std::to_string(id) +
                          ", which does not exist");
            }
        }
        if (b.material[k] < 0 || static_cast<std::size_t>(b.material[k]) >= nmat) {
            fail_data(
                "/bonds/material[" + std::to_string(k) + "] = " + std::to_string(b.material[k]) +
                " is out of range: model.json defines " + std::to_string(nmat) + " materials");
        }
    }
}

// Duplicate bonds: bucket the bond rows by the row of their first particle (counting sort),
// then sort each bucket by second id. Requires valid, ordered bonds.
template <class Row>
void check_duplicate_bonds(const BondSet& b, std::size_t nparticles, const IdIndex& index) {
    const std::size_t m = b.size();
    std::vector<Row> start(nparticles + 1, 0);
    std::vector<Row> owner(m);
    for (std::size_t k = 0; k < m; ++k) {
        owner[k] = static_cast<Row>(index.row(b.pairs[k][0]));
        ++start[owner[k] + 1];
    }
    for (std::size_t i = 0; i < nparticles; ++i)
        start[i + 1] += start[i];
    std::vector<Row> rows(m);
    {
        std::vector<Row> fill(start.begin(), start.end() - 1);
        for (std::size_t k = 0; k < m; ++k)
            rows[fill[owner[k]]++] = static_cast<Row>(k);
    }
    owner.clear();
    owner.shrink_to_fit();
    std::size_t best_first = kNoRow, best_second = kNoRow;
    for (std::size_t i = 0; i < nparticles; ++i) {
        const auto begin = rows.begin() + static_cast<std::ptrdiff_t>(start[i]);
        const auto end = rows.begin() + static_cast<std::ptrdiff_t>(start[i + 1]);
        if (end - begin < 2)
            continue;
        // Sort by (second id, row): equal bonds end up adjacent and in row order. Buckets are
        // small (the bonds of one particle): insertion sort, no allocation.
        auto less = [&](Row x, Row y) {
            return b.pairs[x][1] < b.pairs[y][1] || (b.pairs[x][1] == b.pairs[y][1] && x < y);
        };
        if (end - begin <= 32) {
            for (auto it = begin + 1; it < end; ++it) {
                const Row value = *it;
                auto hole = it;
                for (; hole > begin && less(value, *(hole - 1)); --hole)
                    *hole = *(hole - 1);
                *hole = value;
            }
        } else {
            std::sort(begin, end, less);
        }
        for (auto it = begin + 1; it < end; ++it) {
            if (b.pairs[*it][1] == b.pairs[*(it - 1)][1] && *it < best_second) {
                best_first = *(it - 1);
                best_second = *it;
            }
        }
    }
    if (best_second != kNoRow) {
        fail_data("/bonds/pairs: duplicate bond " + pair_string(b.pairs[best_second]) +
                  " at rows " + std::to_string(best_first) + " and " + std::to_string(best_second));
    }
}

void check_periodic(const ModelConfig& config, const ModelData& data, const IdIndex& index) {
    const DomainConfig& d = config.domain;
    if (!d.periodic[0] && !d.periodic[1] && !d.periodic[2])
        return;
    if (!d.box_min || !d.box_max) {
        fail_config("domain: a periodic domain needs box_min and box_max");
    }
    const Vec3& lo = *d.box_min;
    const Vec3& hi = *d.box_max;
    Vec3 period{};
    for (int a = 0; a < 3; ++a) {
        if (!d.periodic[a])
            continue;
        period[a] = hi[a] - lo[a];
        if (!(period[a] > 0) || !std::isfinite(period[a])) {
            fail_config(std::string("domain: the periodic box is empty along ") + kAxisName[a] +
                        " (box_min " + vec(lo) + ", box_max " + vec(hi) + ")");
        }
    }
    const ParticleSet& p = data.particles;
    for (std::size_t k = 0; k < p.size(); ++k) {
        for (int a = 0; a < 3; ++a) {
            if (d.periodic[a] && !(p.position[k][a] >= lo[a] && p.position[k][a] < hi[a])) {
                fail_data("/particles/position[" + std::to_string(k) + "] = " + vec(p.position[k]) +
                          " is outside the periodic box [" + num(lo[a]) + ", " + num(hi[a]) +
                          ") along " + kAxisName[a]);
            }
        }
    }
    // A bond, after the minimum image convention, must be shorter than half of every period:
    // otherwise its image is ambiguous (or another image of the pair is as close).
    for (std::size_t k = 0; k < data.bonds.size(); ++k) {
        const auto& pair = data.bonds.pairs[k];
        const Vec3& xa = p.position[index.row(pair[0])];
        const Vec3& xb = p.position[index.row(pair[1])];
        Vec3 dx{};
        double length2 = 0;
        for (int a = 0; a < 3; ++a) {
            dx[a] = xb[a] - xa[a];
            if (d.periodic[a])
                dx[a] -= period[a] * std::nearbyint(dx[a] / period[a]);
            length2 += dx[a] * dx[a];
        }
        const double length = std::sqrt(length2);
        for (int a = 0; a < 3; ++a) {
            if (d.periodic[a] && !(2 * length < period[a])) {
                fail_data("/bonds/pairs[" + std::to_string(k) + "] = " + pair_string(pair) +
                          " has length " + num(length) +
                          " m after the minimum image, not shorter than half the period along " +
                          kAxisName[a] + " (" + num(period[a]) + " m)");
            }
        }
    }
}

void check_selections(const ModelConfig& config, const ParticleSet& p) {
    const Bounds bounds = bounds_of(p);
    const double spacing = config.lattice.spacing;
    const std::string span = p.size() == 0
                                 ? std::string("there are no particles")
                                 : "particles span " + vec(bounds.min) + " to " + vec(bounds.max);
    auto selects_any = [&](const Region& region) {
        for (const Vec3& x : p.position) {
            if (region_contains(region, x, bounds, spacing))
                return true;
        }
        return false;
    };
    for (std::size_t k = 0; k < config.boundaries.size(); ++k) {
        const BoundaryConfig& b = config.boundaries[k];
        if (!selects_any(b.region)) {
            fail_config("boundaries[" + std::to_string(k) + "] (\"" + b.name +
                        "\") selects no particle (" + describe(b.region) + "; " + span + ")");
        }
    }
    for (std::size_t k = 0; k < config.initial.size(); ++k) {
        const InitialCondition& ic = config.initial[k];
        if (!selects_any(ic.region)) {
            fail_config("initial[" + std::to_string(k) + "] selects no particle (" +
                        describe(ic.region) + "; " + span + ")");
        }
    }
    // A probe records the particle nearest to its position: it selects one whenever the model
    // has particles and the position is finite.
    for (std::size_t k = 0; k < config.output.probes.size(); ++k) {
        const ProbeConfig& probe = config.output.probes[k];
        const Vec3& x = probe.position;
        if (p.size() == 0 || !std::isfinite(x[0]) || !std::isfinite(x[1]) || !std::isfinite(x[2])) {
            fail_config("output.probes[" + std::to_string(k) + "] (\"" + probe.name + "\") at " +
                        vec(x) + " selects no particle (" + span + ")");
        }
    }
}

// A ConfigError with the file name in front of its message; path() is unchanged.
class FileConfigError : public ConfigError {
public:
    FileConfigError(const ConfigError& e, const std::string& file)
        : ConfigError(e.path(), strip(e.what(), e.path())), message_(file + ": " + e.what()) {}
    const char* what() const noexcept override { return message_.c_str(); }

private:
    static std::string strip(const std::string& message, const std::string& path) {
        const std::string prefix = path + ": ";
        return message.compare(0, prefix.size(), prefix) == 0 ? message.substr(prefix.size())
                                                              : message;
    }
    std::string message_;
};

} // namespace

void validate_model(const ModelConfig& config, const ModelData& data) {
    check_lengths(data);
    const IdIndex index(data.particles.id);
    check_particle_values(config, data.particles);
    check_bond_values(config, data.bonds, index);
    if (data.particles.size() < std::numeric_limits<std::uint32_t>::max() &&
        data.bonds.size() < std::numeric_limits<std::uint32_t>::max()) {
        check_duplicate_bonds<std::uint32_t>(data.bonds, data.particles.size(), index);
    } else {
        check_duplicate_bonds<std::uint64_t>(data.bonds, data.particles.size(), index);
    }
    check_periodic(config, data, index);
    check_selections(config, data.particles);
}

Model load_model(const fs::path& dir, const ModelLimits& limits) {
    Model model;
    model.dir = dir;
    const fs::path json = dir / kModelJson;
    try {
        model.config = load_model_config(json);
    } catch (const ConfigError& e) {
        const std::string what = e.what();
        if (what.starts_with(kModelJson) || what.starts_with(json.string()))
            throw;
        throw FileConfigError(e, kModelJson);
    }
    model.data = read_particles_h5(dir / kParticlesH5, limits);
    validate_model(model.config, model.data);
    return model;
}

void save_model(const fs::path& dir, const ModelConfig& config, const ModelData& data) {
    validate_model(config, data);
    std::error_code ec;
    fs::create_directories(dir, ec);
    if (ec)
        throw Error(ErrorCode::Io, dir.string() + ": cannot create folder: " + ec.message());
    write_particles_h5(dir / kParticlesH5, data);
    write_file_atomic(dir / kModelJson, to_json(config).dump(2) + "\n");
}

} // namespace dlsm
