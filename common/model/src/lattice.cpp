// Lattice builders (lattice.hpp).
//
// Contracts (in addition to the header):
// - Sites. SC-18 and Random start from the simple cubic grid box_min + d·(i, j, k); FCC-12
//   from the doubled integer grid box_min + (a/2)·(I, J, K) with I + J + K even, a = d√2 the
//   cubic cell edge (4 sites per cell: (0,0,0), (½,½,0), (½,0,½), (0,½,½) in units of a). A
//   site is in the box when box_min ≤ site ≤ box_max + 1e-9·d per component, so a box of
//   extent (n − 1)·d holds n SC sites per direction.
// - Periodic directions. The period P = box_max − box_min must be n·d (SC-18, Random) or n·a
//   (FCC-12) within 1e-9·P, and at least twice the longest bond (SC-18: d√2, FCC-12: d,
//   Random: cutoff), so that no pair is bonded through two images: SC-18 needs n ≥ 3,
//   FCC-12 n ≥ 2 cells, Random (cutoff 1.5 d) n ≥ 3. Sites are generated at 0..n−1 steps
//   (those at box_max are the images of those at box_min); particles lie in [box_min, box_max).
//   A bond across the boundary joins i and the nearest image of j (minimum image).
// - Ids 0..N−1 in build order of the kept sites: SC-18 and Random x fastest, then y, then z;
//   FCC-12 cubic cells x fastest, then y, then z, and within a cell the 4 basis sites in the
//   order above (basis sites outside the box skipped).
// - Regions. keep, holes and materials are evaluated with region_contains() on the lattice
//   site (for Random: the unjittered site), with Bounds{box_min, box_max} for Face regions
//   and the spacing d as tolerance scale. A site is kept if it is inside any keep region (all
//   sites if keep is empty) and inside no hole. Its material is default_material overridden
//   by every MaterialRegion containing it, in order (the last one wins).
// - Bonds. Each listed once as (a, b), a < b, sorted by (a, b). Bond material: the common
//   material, else the InterfaceRule for the pair (either order), else the smaller index.
//   SC-18 and FCC-12 bonds come from integer grid offsets (exact, no distance search).
// - Volumes / radii: SC-18 and Random d³ and d/2; FCC-12 d³/√2 and d/2.
// - Memory: O(number of candidate sites in the box) (an int32 index grid, or for Random a cell
//   list of at most 2 N + 8 cells, plus the output); no allocation per site. At most
//   2^31 − 1 candidate sites (grid points for FCC-12). spec.jitter and spec.cutoff are only
//   read (and checked) for Random.
//
// Random packing (LatticeType::Random) and its honest limits. It is a jittered simple cubic
// lattice: every candidate SC site, in site order, draws three offsets uniform in
// [−jitter·d, +jitter·d) (x, y, z) from std::mt19937_64(seed), *before* keep/holes filtering,
// so that removing sites (a hole, a keep region) leaves every other particle where it was.
// The uniform variate is (engine() >> 11)·2^−53, not std::uniform_real_distribution, so the
// same seed gives the same bits with every standard library. Particles are then bonded to
// every particle closer than the cutoff (strictly; minimum-image distance in periodic
// directions), found with a cell list. Limits:
// - It is not a physical random packing (no Poisson-disk / RSA / compaction): it keeps the
//   memory of the cubic grid, and each particle stays in its own cube of side 2·jitter·d
//   around its site (jitter < ½), so two particles are never closer than d·(1 − 2·jitter).
// - Volumes are the nominal d³ per particle (the site's SC cube, as for SC-18), not Voronoi
//   cell volumes; radii are the nominal d/2 (particles may overlap). Near the outer
//   surfaces (non-periodic directions) particles stick out of the box by up to jitter·d.
// - Coordination varies from particle to particle (edge-diagonal neighbours at ~d√2 are
//   bonded or not, body diagonals at ~d√3 may be). Face neighbours are always bonded only if
//   (1 + 2·jitter)² + 8·jitter² < (cutoff/d)²: with the default cutoff 1.5·d, jitter < 0.196
//   (the default jitter 0.25 can leave some unbonded). Connectivity is not guaranteed.
// - α = Σl²/V has no closed form (bulk_cell refuses Random); measure it from the data.
// - Jittered positions in periodic directions are wrapped into [box_min, box_max).
#include "dlsm/model/lattice.hpp"

#include <algorithm>
#include <array>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include "dlsm/base/error.hpp"

namespace dlsm {
namespace {

constexpr double kTol = 1e-9; // relative tolerance of site/box and period tests
constexpr std::int64_t kMaxGridPoints = std::numeric_limits<std::int32_t>::max();
constexpr double kSqrt2 = 1.41421356237309504880;

std::string num(double v) {
    std::array<char, 64> buf{};
    const auto r = std::to_chars(buf.data(), buf.data() + buf.size(), v);
    return std::string(buf.data(), r.ptr);
}

std::string indexed(const char* name, std::size_t k) {
    return std::string(name) + "[" + std::to_string(k) + "]";
}

[[noreturn]] void refuse(const std::string& message) {
    throw Error(ErrorCode::InvalidConfig, "LatticeSpec." + message);
}

// Field checks shared by every lattice type (spacing, box, materials, Random parameters).
// Returns the Random bond cutoff (m), or 0 for the other types.
double check_spec(const LatticeSpec& spec) {
    const double d = spec.spacing;
    if (!std::isfinite(d) || d <= 0) {
        refuse("spacing = " + num(d) + ": must be a finite length > 0 (m)");
    }
    for (std::size_t k = 0; k < 3; ++k) {
        if (!std::isfinite(spec.box_min[k])) {
            refuse(indexed("box_min", k) + " = " + num(spec.box_min[k]) + ": must be finite");
        }
        if (!std::isfinite(spec.box_max[k])) {
            refuse(indexed("box_max", k) + " = " + num(spec.box_max[k]) + ": must be finite");
        }
        if (spec.box_max[k] < spec.box_min[k]) {
            refuse(indexed("box_max", k) + " = " + num(spec.box_max[k]) + " < " +
                   indexed("box_min", k) + " = " + num(spec.box_min[k]) + ": inverted box");
        }
    }
    if (spec.default_material < 0) {
        refuse("default_material = " + std::to_string(spec.default_material) + ": must be >= 0");
    }
    for (std::size_t i = 0; i < spec.materials.size(); ++i) {
        if (spec.materials[i].material < 0) {
            refuse(indexed("materials", i) +
                   ".material = " + std::to_string(spec.materials[i].material) + ": must be >= 0");
        }
    }
    for (std::size_t i = 0; i < spec.interfaces.size(); ++i) {
        const InterfaceRule& r = spec.interfaces[i];
        const std::string name = indexed("interfaces", i);
        if (r.material_a < 0 || r.material_b < 0 || r.bond_material < 0) {
            refuse(name + " = {" + std::to_string(r.material_a) + ", " +
                   std::to_string(r.material_b) + ", " + std::to_string(r.bond_material) +
                   "}: material indices must be >= 0");
        }
        if (r.material_a == r.material_b) {
            refuse(name + ": material_a = material_b = " + std::to_string(r.material_a) +
                   " (bonds within one material always take that material)");
        }
        for (std::size_t j = 0; j < i; ++j) {
            const InterfaceRule& q = spec.interfaces[j];
            const bool same_pair = (q.material_a == r.material_a && q.material_b == r.material_b) ||
                                   (q.material_a == r.material_b && q.material_b == r.material_a);
            if (same_pair && q.bond_material != r.bond_material) {
                refuse(name + " and " + indexed("interfaces", j) + ": conflicting rules for " +
                       "materials " + std::to_string(r.material_a) + " and " +
                       std::to_string(r.material_b));
            }
        }
    }
    if (spec.type != LatticeType::Random)
        return 0;
    if (!std::isfinite(spec.jitter) || spec.jitter < 0 || spec.jitter >= 0.5) {
        refuse("jitter = " + num(spec.jitter) + ": must be in [0, 0.5) (fraction of spacing)");
    }
    if (spec.cutoff == 0)
        return 1.5 * d;
    if (!std::isfinite(spec.cutoff) || spec.cutoff <= d) {
        refuse("cutoff = " + num(spec.cutoff) + ": must be > spacing = " + num(d) +
               " (m), or 0 for the default 1.5 × spacing");
    }
    return spec.cutoff;
}

// One direction of the site grid.
struct Axis {
    std::int64_t points = 0; // grid points (SC sites, or FCC half-cell points)
    bool periodic = false;
    double period = 0; // m: box extent, when periodic
};

// step: grid step (m); cell: periodic repeat unit (m), `steps_per_cell` grid steps;
// longest_bond (m) bounds the period from below.
Axis make_axis(const LatticeSpec& spec, std::size_t k, double step, double cell, int steps_per_cell,
               double longest_bond, const char* cell_name) {
    Axis axis;
    const double extent = spec.box_max[k] - spec.box_min[k];
    double points = 0;
    if (spec.periodic[k]) {
        axis.periodic = true;
        axis.period = extent;
        const double cells = std::round(extent / cell);
        const std::string what = indexed("periodic", k) + ": period " + indexed("box_max", k) +
                                 " − " + indexed("box_min", k) + " = " + num(extent);
        if (!(cells >= 1) || std::abs(extent - cells * cell) > kTol * extent) {
            refuse(what + " is not a whole number of " + cell_name + " (" + num(cell) +
                   " m): it is " + num(extent / cell) + " of them");
        }
        if (extent < 2 * longest_bond * (1 - kTol)) {
            refuse(what + " is shorter than twice the longest bond (2 × " + num(longest_bond) +
                   " = " + num(2 * longest_bond) + " m), so a pair would be bonded twice");
        }
        points = cells * steps_per_cell;
    } else {
        points = std::floor(extent / step + kTol * spec.spacing / step) + 1;
    }
    if (!(points <= static_cast<double>(kMaxGridPoints))) {
        refuse("box_max − box_min = " + num(extent) + " along " + indexed("axis", k) +
               " holds more than " + std::to_string(kMaxGridPoints) +
               " lattice sites; use a larger spacing");
    }
    axis.points = static_cast<std::int64_t>(points);
    return axis;
}

std::array<Axis, 3> make_axes(const LatticeSpec& spec, double step, double cell, int steps_per_cell,
                              double longest_bond, const char* cell_name) {
    std::array<Axis, 3> axes;
    double total = 1;
    for (std::size_t k = 0; k < 3; ++k) {
        axes[k] = make_axis(spec, k, step, cell, steps_per_cell, longest_bond, cell_name);
        total *= static_cast<double>(axes[k].points);
    }
    if (total > static_cast<double>(kMaxGridPoints)) {
        refuse("box [box_min, box_max] holds " + num(total) + " lattice sites, more than " +
               std::to_string(kMaxGridPoints) + "; use a larger spacing or a smaller box");
    }
    return axes;
}

// Keep/holes and material selection on lattice sites.
class SiteRules {
public:
    explicit SiteRules(const LatticeSpec& spec) : spec_(spec), box_{spec.box_min, spec.box_max} {}

    bool kept(const Vec3& x) const {
        bool in = spec_.keep.empty();
        for (const Region& r : spec_.keep) {
            if (region_contains(r, x, box_, spec_.spacing)) {
                in = true;
                break;
            }
        }
        if (!in)
            return false;
        for (const Region& r : spec_.holes) {
            if (region_contains(r, x, box_, spec_.spacing))
                return false;
        }
        return true;
    }

    std::int32_t material(const Vec3& x) const {
        int m = spec_.default_material;
        for (const MaterialRegion& r : spec_.materials) {
            if (region_contains(r.region, x, box_, spec_.spacing))
                m = r.material;
        }
        return m;
    }

    std::int32_t bond_material(std::int32_t a, std::int32_t b) const {
        if (a == b)
            return a;
        for (const InterfaceRule& r : spec_.interfaces) {
            if ((r.material_a == a && r.material_b == b) ||
                (r.material_a == b && r.material_b == a)) {
                return r.bond_material;
            }
        }
        return std::min(a, b);
    }

private:
    const LatticeSpec& spec_;
    Bounds box_;
};

[[noreturn]] void refuse_empty(const LatticeSpec& spec) {
    refuse("keep/holes: no lattice site of the box [box_min, box_max] is kept (" +
           std::to_string(spec.keep.size()) + " keep regions, " +
           std::to_string(spec.holes.size()) + " holes)");
}

void add_particle(ParticleSet& p, std::int64_t id, const Vec3& x, double volume, double radius,
                  std::int32_t material) {
    p.id.push_back(id);
    p.position.push_back(x);
    p.volume.push_back(volume);
    p.radius.push_back(radius);
    p.material.push_back(material);
}

// Appends the bonds (i, j) for the sorted ids in `js` (all > i).
void add_bonds(ModelData& data, const SiteRules& rules, std::int64_t i, const std::int32_t* js,
               std::size_t count) {
    const std::int32_t mi = data.particles.material[static_cast<std::size_t>(i)];
    for (std::size_t n = 0; n < count; ++n) {
        const std::int64_t j = js[n];
        data.bonds.pairs.push_back({i, j});
        data.bonds.material.push_back(
            rules.bond_material(mi, data.particles.material[static_cast<std::size_t>(j)]));
    }
}

// ---------------------------------------------------------------------------------------------
// SC-18 and FCC-12: sites on an integer grid, bonds from integer offsets.
ModelData build_grid_lattice(const LatticeSpec& spec) {
    const bool fcc = spec.type == LatticeType::FCC12;
    const double d = spec.spacing;
    const double a = d * kSqrt2; // FCC cubic cell edge
    const double step = fcc ? 0.5 * a : d;
    const std::array<Axis, 3> ax = fcc ? make_axes(spec, step, a, 2, d, "FCC cubic cells")
                                       : make_axes(spec, step, d, 1, d * kSqrt2, "spacings");
    const double volume = fcc ? d * d * d / kSqrt2 : d * d * d;
    const double radius = 0.5 * d;
    const std::int64_t nx = ax[0].points, ny = ax[1].points, nz = ax[2].points;

    // Visits the grid points that are sites, in id order: f(I, J, K).
    auto for_each_site = [&](auto&& f) {
        if (!fcc) {
            for (std::int64_t k = 0; k < nz; ++k)
                for (std::int64_t j = 0; j < ny; ++j)
                    for (std::int64_t i = 0; i < nx; ++i)
                        f(i, j, k);
            return;
        }
        static constexpr std::array<std::array<std::int64_t, 3>, 4> basis{
            {{0, 0, 0}, {1, 1, 0}, {1, 0, 1}, {0, 1, 1}}};
        const std::int64_t cx = (nx + 1) / 2, cy = (ny + 1) / 2, cz = (nz + 1) / 2;
        for (std::int64_t k = 0; k < cz; ++k)
            for (std::int64_t j = 0; j < cy; ++j)
                for (std::int64_t i = 0; i < cx; ++i)
                    for (const auto& b : basis) {
                        const std::int64_t I = 2 * i + b[0], J = 2 * j + b[1], K = 2 * k + b[2];
                        if (I < nx && J < ny && K < nz)
                            f(I, J, K);
                    }
    };
    auto site_position = [&](std::int64_t i, std::int64_t j, std::int64_t k) {
        return Vec3{spec.box_min[0] + step * static_cast<double>(i),
                    spec.box_min[1] + step * static_cast<double>(j),
                    spec.box_min[2] + step * static_cast<double>(k)};
    };

    const SiteRules rules(spec);
    std::vector<std::int32_t> grid(static_cast<std::size_t>(nx * ny * nz), -1); // → id
    const std::size_t expected = fcc ? grid.size() / 2 + 1 : grid.size();
    ModelData data;
    ParticleSet& p = data.particles;
    p.id.reserve(expected);
    p.position.reserve(expected);
    p.volume.reserve(expected);
    p.radius.reserve(expected);
    p.material.reserve(expected);
    std::int32_t next_id = 0;
    for_each_site([&](std::int64_t i, std::int64_t j, std::int64_t k) {
        const Vec3 x = site_position(i, j, k);
        if (!rules.kept(x))
            return;
        grid[static_cast<std::size_t>(i + nx * (j + ny * k))] = next_id;
        add_particle(p, next_id, x, volume, radius, rules.material(x));
        ++next_id;
    });
    if (next_id == 0)
        refuse_empty(spec);

    // Neighbour offsets: SC-18 6 faces + 12 edges; FCC-12 the 12 (±1, ±1, 0)-type offsets.
    std::vector<std::array<std::int64_t, 3>> offsets;
    for (std::int64_t dz = -1; dz <= 1; ++dz)
        for (std::int64_t dy = -1; dy <= 1; ++dy)
            for (std::int64_t dx = -1; dx <= 1; ++dx) {
                const std::int64_t nonzero = (dx != 0) + (dy != 0) + (dz != 0);
                if (fcc ? nonzero == 2 : (nonzero == 1 || nonzero == 2)) {
                    offsets.push_back({dx, dy, dz});
                }
            }
    // Neighbour grid coordinate along one axis, or −1 outside a non-periodic box.
    auto wrap = [](const Axis& axis, std::int64_t c) -> std::int64_t {
        if (c >= 0 && c < axis.points)
            return c;
        if (!axis.periodic)
            return -1;
        return c < 0 ? c + axis.points : c - axis.points;
    };

    data.bonds.pairs.reserve(static_cast<std::size_t>(next_id) * offsets.size() / 2);
    data.bonds.material.reserve(static_cast<std::size_t>(next_id) * offsets.size() / 2);
    std::array<std::int32_t, 18> js{};
    for_each_site([&](std::int64_t i, std::int64_t j, std::int64_t k) {
        const std::int32_t id = grid[static_cast<std::size_t>(i + nx * (j + ny * k))];
        if (id < 0)
            return;
        std::size_t count = 0;
        for (const auto& o : offsets) {
            const std::int64_t ni = wrap(ax[0], i + o[0]);
            const std::int64_t nj = wrap(ax[1], j + o[1]);
            const std::int64_t nk = wrap(ax[2], k + o[2]);
            if (ni < 0 || nj < 0 || nk < 0)
                continue;
            const std::int32_t other = grid[static_cast<std::size_t>(ni + nx * (nj + ny * nk))];
            if (other > id)
                js[count++] = other;
        }
        std::sort(js.begin(), js.begin() + static_cast<std::ptrdiff_t>(count));
        add_bonds(data, rules, id, js.data(), count);
    });
    return data;
}

// ---------------------------------------------------------------------------------------------
// Random: jittered simple cubic sites, bonds by a cell-list distance search.

// Uniform in [0, 1) from the top 53 bits of the engine output (portable across libraries).
double uniform01(std::mt19937_64& engine) {
    return static_cast<double>(engine() >> 11) * 0x1.0p-53;
}

// The kept sites of the jittered simple cubic grid, ids 0, 1, ... in x-fastest order. Every
// candidate draws its three offsets (uniform in ±jitter d per axis), kept or not, so positions
// do not depend on holes; a jittered site that leaves a periodic box is wrapped into it.
void place_random_sites(const LatticeSpec& spec, const std::array<Axis, 3>& ax,
                        const SiteRules& rules, ParticleSet& p) {
    const double d = spec.spacing;
    const std::int64_t nx = ax[0].points, ny = ax[1].points, nz = ax[2].points;
    const double volume = d * d * d;
    const double radius = 0.5 * d;
    const double amplitude = spec.jitter * d;
    const auto candidates = static_cast<std::size_t>(nx * ny * nz);
    p.id.reserve(candidates);
    p.position.reserve(candidates);
    p.volume.reserve(candidates);
    p.radius.reserve(candidates);
    p.material.reserve(candidates);
    std::mt19937_64 engine(spec.seed);
    std::int32_t next_id = 0;
    for (std::int64_t k = 0; k < nz; ++k)
        for (std::int64_t j = 0; j < ny; ++j)
            for (std::int64_t i = 0; i < nx; ++i) {
                const std::array<std::int64_t, 3> ijk{i, j, k};
                Vec3 site{}, x{};
                for (std::size_t c = 0; c < 3; ++c) {
                    // Drawn for every candidate, kept or not (positions independent of holes).
                    const double offset = (2 * uniform01(engine) - 1) * amplitude;
                    site[c] = spec.box_min[c] + d * static_cast<double>(ijk[c]);
                    x[c] = site[c] + offset;
                    if (ax[c].periodic) {
                        const double lo = spec.box_min[c], hi = spec.box_max[c];
                        if (x[c] < lo)
                            x[c] += ax[c].period;
                        if (x[c] >= hi)
                            x[c] -= ax[c].period;
                        if (x[c] >= hi || x[c] < lo)
                            x[c] = lo; // rounding at the seam
                    }
                }
                if (!rules.kept(site))
                    continue;
                add_particle(p, next_id, x, volume, radius, rules.material(site));
                ++next_id;
            }
    if (next_id == 0)
        refuse_empty(spec);
}

// Particles binned into cells at least `cutoff` wide (periodic directions: the box; others:
// the particles' bounds), at most ~2 N cells in all; ids ascending within each cell.
class CellList {
public:
    CellList(const LatticeSpec& spec, const std::array<Axis, 3>& ax,
             const std::vector<Vec3>& positions, double cutoff)
        : ax_(ax) {
        const std::size_t n = positions.size();
        for (std::size_t c = 0; c < 3; ++c) {
            double extent = 0;
            if (ax[c].periodic) {
                lo_[c] = spec.box_min[c];
                extent = ax[c].period;
            } else {
                double mn = positions[0][c], mx = mn;
                for (const Vec3& x : positions) {
                    mn = std::min(mn, x[c]);
                    mx = std::max(mx, x[c]);
                }
                lo_[c] = mn;
                extent = mx - mn;
            }
            cells_[c] = std::max<std::int64_t>(
                1, static_cast<std::int64_t>(std::floor(extent / (cutoff * (1 + kTol)))));
            width_[c] = extent;
        }
        const auto cell_limit = static_cast<std::int64_t>(2 * n + 8);
        while (cells_[0] * cells_[1] * cells_[2] > cell_limit) {
            auto& largest = *std::max_element(cells_.begin(), cells_.end());
            largest = std::max<std::int64_t>(1, largest / 2);
        }
        for (std::size_t c = 0; c < 3; ++c) {
            width_[c] = width_[c] > 0 ? width_[c] / static_cast<double>(cells_[c]) : 1.0;
        }
        const auto total_cells = static_cast<std::size_t>(cells_[0] * cells_[1] * cells_[2]);
        start_.assign(total_cells + 1, 0);
        items_.resize(n);
        for (std::size_t i = 0; i < n; ++i)
            ++start_[cell_index(positions[i]) + 1];
        for (std::size_t c = 0; c < total_cells; ++c)
            start_[c + 1] += start_[c];
        std::vector<std::int64_t> fill(start_.begin(), start_.end() - 1);
        for (std::size_t i = 0; i < n; ++i) // ids ascending within each cell
            items_[static_cast<std::size_t>(fill[cell_index(positions[i])]++)] =
                static_cast<std::int32_t>(i);
    }

    // Cell of `x` along axis c (clamped into the grid).
    std::int64_t cell_of(const Vec3& x, std::size_t c) const {
        const auto v = static_cast<std::int64_t>(std::floor((x[c] - lo_[c]) / width_[c]));
        return std::clamp<std::int64_t>(v, 0, cells_[c] - 1);
    }
    std::size_t linear(std::int64_t i, std::int64_t j, std::int64_t k) const {
        return static_cast<std::size_t>(i + cells_[0] * (j + cells_[1] * k));
    }
    std::size_t cell_index(const Vec3& x) const {
        return linear(cell_of(x, 0), cell_of(x, 1), cell_of(x, 2));
    }
    // Distinct neighbour cells along one axis (periodic: wrapped, deduplicated).
    std::size_t neighbour_cells(std::size_t c, std::int64_t cell,
                                std::array<std::int64_t, 3>& out) const {
        std::size_t count = 0;
        for (std::int64_t dc = -1; dc <= 1; ++dc) {
            std::int64_t v = cell + dc;
            if (ax_[c].periodic) {
                v = (v + cells_[c]) % cells_[c];
            } else if (v < 0 || v >= cells_[c]) {
                continue;
            }
            if (std::find(out.begin(), out.begin() + static_cast<std::ptrdiff_t>(count), v) ==
                out.begin() + static_cast<std::ptrdiff_t>(count)) {
                out[count++] = v;
            }
        }
        return count;
    }
    // The particles of `cell`: items()[start(cell)] up to items()[start(cell + 1)].
    std::int64_t start(std::size_t cell) const { return start_[cell]; }
    std::int32_t item(std::int64_t s) const { return items_[static_cast<std::size_t>(s)]; }

private:
    const std::array<Axis, 3>& ax_;
    std::array<double, 3> lo_{}, width_{};
    std::array<std::int64_t, 3> cells_{};
    std::vector<std::int64_t> start_; // per cell: first index into items_; one more at the end
    std::vector<std::int32_t> items_; // particle ids, cell by cell
};

// Bonds between particles closer than `cutoff` (minimum image along periodic directions),
// each particle's partners j > i appended in ascending order.
void add_random_bonds(ModelData& data, const SiteRules& rules, const std::array<Axis, 3>& ax,
                      const CellList& grid, double spacing, double cutoff) {
    const ParticleSet& p = data.particles;
    const std::size_t n = p.position.size();
    const double pi = 3.14159265358979323846;
    const double per_particle = 2.0 * pi / 3.0 * std::pow(cutoff / spacing, 3);
    const auto expected_bonds = static_cast<std::size_t>(per_particle * static_cast<double>(n));
    data.bonds.pairs.reserve(expected_bonds);
    data.bonds.material.reserve(expected_bonds);
    const double cutoff2 = cutoff * cutoff;
    std::vector<std::int32_t> js; // reused: no allocation per particle once grown
    for (std::size_t i = 0; i < n; ++i) {
        const Vec3& xi = p.position[i];
        std::array<std::array<std::int64_t, 3>, 3> nb{};
        std::array<std::size_t, 3> nbn{};
        for (std::size_t c = 0; c < 3; ++c)
            nbn[c] = grid.neighbour_cells(c, grid.cell_of(xi, c), nb[c]);
        js.clear();
        for (std::size_t a = 0; a < nbn[2]; ++a)
            for (std::size_t b = 0; b < nbn[1]; ++b)
                for (std::size_t e = 0; e < nbn[0]; ++e) {
                    const std::size_t cell = grid.linear(nb[0][e], nb[1][b], nb[2][a]);
                    for (std::int64_t s = grid.start(cell); s < grid.start(cell + 1); ++s) {
                        const std::int32_t j = grid.item(s);
                        if (static_cast<std::size_t>(j) <= i)
                            continue;
                        const Vec3& xj = p.position[static_cast<std::size_t>(j)];
                        double r2 = 0;
                        for (std::size_t c = 0; c < 3; ++c) {
                            double dx = xj[c] - xi[c];
                            if (ax[c].periodic) {
                                dx -= ax[c].period * std::round(dx / ax[c].period);
                            }
                            r2 += dx * dx;
                        }
                        if (r2 < cutoff2)
                            js.push_back(j);
                    }
                }
        std::sort(js.begin(), js.end());
        add_bonds(data, rules, static_cast<std::int64_t>(i), js.data(), js.size());
    }
}

ModelData build_random_lattice(const LatticeSpec& spec, double cutoff) {
    const std::array<Axis, 3> ax =
        make_axes(spec, spec.spacing, spec.spacing, 1, cutoff, "spacings");
    const SiteRules rules(spec);
    ModelData data;
    place_random_sites(spec, ax, rules, data.particles);
    const CellList grid(spec, ax, data.particles.position, cutoff);
    add_random_bonds(data, rules, ax, grid, spec.spacing, cutoff);
    return data;
}

} // namespace

ModelData build_lattice(const LatticeSpec& spec) {
    const double cutoff = check_spec(spec);
    switch (spec.type) {
    case LatticeType::SC18:
    case LatticeType::FCC12:
        return build_grid_lattice(spec);
    case LatticeType::Random:
        return build_random_lattice(spec, cutoff);
    }
    refuse("type = " + std::to_string(static_cast<int>(spec.type)) + ": unknown lattice type");
}

BulkCell bulk_cell(LatticeType type, double spacing) {
    if (!std::isfinite(spacing) || spacing <= 0) {
        refuse("spacing = " + num(spacing) + ": must be a finite length > 0 (m)");
    }
    const double d = spacing;
    switch (type) {
    case LatticeType::SC18:
        return BulkCell{d * d * d, 15 * d * d};
    case LatticeType::FCC12:
        return BulkCell{d * d * d / kSqrt2, 6 * d * d};
    case LatticeType::Random:
        throw Error(ErrorCode::InvalidConfig,
                    "bulk_cell: random packings have no closed-form bulk cell (type = random); "
                    "measure V and Σl² from the lattice data");
    }
    refuse("type = " + std::to_string(static_cast<int>(type)) + ": unknown lattice type");
}

} // namespace dlsm
