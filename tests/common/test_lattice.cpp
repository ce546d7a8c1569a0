// Lattice builders (dlsm/common/lattice.hpp): counts checked against brute-force pair
// searches, periodic wrapping, Random reproducibility, regions, materials, ordering, errors.
#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <iostream>
#include <map>
#include <set>
#include <string>
#include <vector>

#include <catch2/catch.hpp>

#include "dlsm/base/error.hpp"
#include "dlsm/model/lattice.hpp"

using dlsm::build_lattice;
using dlsm::LatticeSpec;
using dlsm::LatticeType;
using dlsm::ModelData;
using dlsm::Region;
using dlsm::RegionShape;
using dlsm::Vec3;

namespace {

const double kSqrt2 = std::sqrt(2.0);

LatticeSpec cube_spec(LatticeType type, double d, double extent) {
    LatticeSpec s;
    s.type = type;
    s.spacing = d;
    s.box_min = {0, 0, 0};
    s.box_max = {extent, extent, extent};
    return s;
}

// Minimum-image separation (periods[k] = 0: not periodic).
Vec3 separation(const Vec3& a, const Vec3& b, const Vec3& periods) {
    Vec3 r{};
    for (int k = 0; k < 3; ++k) {
        r[k] = b[k] - a[k];
        if (periods[k] > 0)
            r[k] -= periods[k] * std::round(r[k] / periods[k]);
    }
    return r;
}
double norm(const Vec3& r) {
    return std::sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2]);
}

Vec3 periods_of(const LatticeSpec& s) {
    Vec3 p{};
    for (int k = 0; k < 3; ++k)
        p[k] = s.periodic[k] ? s.box_max[k] - s.box_min[k] : 0;
    return p;
}

// All pairs (a < b) with (minimum-image) distance ≤ limit (inclusive) or < limit (strict).
std::vector<std::array<std::int64_t, 2>> brute_pairs(const ModelData& m, const Vec3& periods,
                                                     double limit, bool strict) {
    std::vector<std::array<std::int64_t, 2>> out;
    const auto& x = m.particles.position;
    for (std::size_t i = 0; i < x.size(); ++i) {
        for (std::size_t j = i + 1; j < x.size(); ++j) {
            const double r = norm(separation(x[i], x[j], periods));
            if (strict ? r < limit : r <= limit) {
                out.push_back({m.particles.id[i], m.particles.id[j]});
            }
        }
    }
    return out;
}

// Structural invariants every builder output must satisfy.
void check_structure(const ModelData& m) {
    const auto n = static_cast<std::int64_t>(m.particles.size());
    REQUIRE(m.particles.position.size() == m.particles.size());
    REQUIRE(m.particles.volume.size() == m.particles.size());
    REQUIRE(m.particles.radius.size() == m.particles.size());
    REQUIRE(m.particles.material.size() == m.particles.size());
    REQUIRE(m.bonds.material.size() == m.bonds.size());
    for (std::int64_t i = 0; i < n; ++i)
        REQUIRE(m.particles.id[static_cast<std::size_t>(i)] == i);
    for (std::size_t k = 0; k < m.bonds.size(); ++k) {
        const auto& b = m.bonds.pairs[k];
        REQUIRE(b[0] >= 0);
        REQUIRE(b[0] < b[1]);
        REQUIRE(b[1] < n);
        if (k > 0)
            REQUIRE(m.bonds.pairs[k - 1] < b); // sorted, hence no duplicates
    }
}

std::vector<int> degrees(const ModelData& m) {
    std::vector<int> deg(m.particles.size(), 0);
    for (const auto& b : m.bonds.pairs) {
        ++deg[static_cast<std::size_t>(b[0])];
        ++deg[static_cast<std::size_t>(b[1])];
    }
    return deg;
}

void require_invalid(const LatticeSpec& s, const std::string& field) {
    try {
        (void)build_lattice(s);
        FAIL("expected Error(InvalidConfig) naming " << field);
    } catch (const dlsm::Error& e) {
        INFO(e.what());
        CHECK(e.code() == dlsm::ErrorCode::InvalidConfig);
        CHECK(std::string(e.what()).find(field) != std::string::npos);
    }
}

// SC grid index of a (possibly jittered, |jitter| < d/2) position.
std::array<long, 3> site_index(const Vec3& x, const LatticeSpec& s) {
    std::array<long, 3> c{};
    for (int k = 0; k < 3; ++k)
        c[k] = std::lround((x[k] - s.box_min[k]) / s.spacing);
    return c;
}

} // namespace

TEST_CASE("SC18 cube counts match a brute-force pair search", "[lattice][sc18]") {
    const double d = 0.5;
    const std::map<int, std::size_t> expected{{2, 24}, {3, 126}, {5, 780}};
    for (const auto& [n, m_exact] : expected) {
        INFO("n = " << n);
        const LatticeSpec s = cube_spec(LatticeType::SC18, d, (n - 1) * d);
        const ModelData m = build_lattice(s);
        check_structure(m);
        REQUIRE(m.particles.size() == static_cast<std::size_t>(n * n * n));
        const auto brute = brute_pairs(m, {0, 0, 0}, d * kSqrt2 * (1 + 1e-9), false);
        REQUIRE(m.bonds.size() == m_exact);
        REQUIRE(m.bonds.pairs == brute); // both sorted by (a, b)
        // Formula: 3 n²(n−1) face bonds + 6 n(n−1)² edge-diagonal bonds.
        REQUIRE(m_exact ==
                static_cast<std::size_t>(3 * n * n * (n - 1) + 6 * n * (n - 1) * (n - 1)));

        for (std::size_t i = 0; i < m.particles.size(); ++i) {
            CHECK(m.particles.volume[i] == Approx(d * d * d));
            CHECK(m.particles.radius[i] == Approx(d / 2));
        }
        // Interior particles: 18 bonds, 6 of length d and 12 of length d√2.
        std::vector<int> faces(m.particles.size(), 0), edges(m.particles.size(), 0);
        for (const auto& b : m.bonds.pairs) {
            const double r =
                norm(separation(m.particles.position[static_cast<std::size_t>(b[0])],
                                m.particles.position[static_cast<std::size_t>(b[1])], {0, 0, 0}));
            const bool face = std::abs(r - d) < 1e-12;
            const bool edge = std::abs(r - d * kSqrt2) < 1e-12;
            REQUIRE((face || edge));
            for (auto id : b)
                ++(face ? faces : edges)[static_cast<std::size_t>(id)];
        }
        int interior = 0;
        for (std::size_t i = 0; i < m.particles.size(); ++i) {
            const Vec3& x = m.particles.position[i];
            bool inside = true;
            for (int k = 0; k < 3; ++k)
                inside = inside && x[k] > 0.5 * d && x[k] < (n - 1.5) * d;
            if (!inside)
                continue;
            ++interior;
            CHECK(faces[i] == 6);
            CHECK(edges[i] == 12);
        }
        CHECK(interior == (n - 2) * (n - 2) * (n - 2));
    }
}

TEST_CASE("SC18 site count uses the 1e-9 d tolerance and a non-zero box origin",
          "[lattice][sc18]") {
    LatticeSpec s = cube_spec(LatticeType::SC18, 0.1, 0);
    s.box_min = {-0.3, 1.0, 2.0};
    s.box_max = {-0.3 + 3 * 0.1, 1.0 + 0.1 * (1 - 1e-10), 2.0 + 0.1 * 0.999}; // 4, 2, 1 sites
    const ModelData m = build_lattice(s);
    check_structure(m);
    REQUIRE(m.particles.size() == 8);
    CHECK(m.particles.position[0] == Vec3{-0.3, 1.0, 2.0});
    CHECK(m.particles.position[7][0] == Approx(0.0).margin(1e-15));
    CHECK(m.particles.position[7][1] == Approx(1.1));
}

TEST_CASE("FCC12 counts match a brute-force nearest-neighbour search", "[lattice][fcc12]") {
    const double d = 0.2;
    const double a = d * kSqrt2;
    for (int cells : {1, 2, 3}) {
        INFO("cells = " << cells);
        const LatticeSpec s = cube_spec(LatticeType::FCC12, d, cells * a);
        const ModelData m = build_lattice(s);
        check_structure(m);
        // (cells+1)³ corners + 3 cells²(cells+1) face centres.
        const int c = cells;
        REQUIRE(m.particles.size() ==
                static_cast<std::size_t>((c + 1) * (c + 1) * (c + 1) + 3 * c * c * (c + 1)));
        const auto brute = brute_pairs(m, {0, 0, 0}, d * (1 + 1e-9), false);
        REQUIRE(m.bonds.pairs == brute);
        for (const auto& b : m.bonds.pairs) {
            const double r =
                norm(separation(m.particles.position[static_cast<std::size_t>(b[0])],
                                m.particles.position[static_cast<std::size_t>(b[1])], {0, 0, 0}));
            REQUIRE(r == Approx(d).epsilon(1e-12));
        }
        const auto deg = degrees(m);
        int interior = 0;
        for (std::size_t i = 0; i < m.particles.size(); ++i) {
            CHECK(m.particles.volume[i] == Approx(d * d * d / kSqrt2));
            CHECK(m.particles.radius[i] == Approx(d / 2));
            const Vec3& x = m.particles.position[i];
            bool inside = true;
            for (int k = 0; k < 3; ++k)
                inside = inside && x[k] > 0.25 * a && x[k] < (c - 0.25) * a;
            if (!inside)
                continue;
            ++interior;
            CHECK(deg[i] == 12);
        }
        if (c == 3)
            CHECK(interior > 0);
    }
}

TEST_CASE("SC18 ids are x fastest, then y, then z", "[lattice][order]") {
    const ModelData m = build_lattice(cube_spec(LatticeType::SC18, 1.0, 3.0));
    const auto& x = m.particles.position;
    for (std::size_t i = 0; i < x.size(); ++i) {
        const auto id = static_cast<long>(i);
        CHECK(x[i][0] == Approx(static_cast<double>(id % 4)));
        CHECK(x[i][1] == Approx(static_cast<double>((id / 4) % 4)));
        // the layer index: NOLINTNEXTLINE(bugprone-integer-division)
        CHECK(x[i][2] == Approx(static_cast<double>(id / 16)));
    }
}

TEST_CASE("FCC12 ids: cubic cells x fastest, then the 4 basis sites", "[lattice][order]") {
    const double d = 1.0, a = d * kSqrt2;
    const ModelData m = build_lattice(cube_spec(LatticeType::FCC12, d, 2 * a));
    const auto& x = m.particles.position;
    // Key (cz, cy, cx, basis) of each site; must increase strictly with the id.
    auto key = [&](const Vec3& p) {
        std::array<long, 3> h{}, cell{};
        for (int k = 0; k < 3; ++k) {
            h[k] = std::lround(p[k] / (a / 2));
            cell[k] = h[k] / 2;
        }
        const std::array<long, 3> b{h[0] % 2, h[1] % 2, h[2] % 2};
        const long basis = b == std::array<long, 3>{0, 0, 0}   ? 0
                           : b == std::array<long, 3>{1, 1, 0} ? 1
                           : b == std::array<long, 3>{1, 0, 1} ? 2
                                                               : 3;
        return std::array<long, 4>{cell[2], cell[1], cell[0], basis};
    };
    for (std::size_t i = 1; i < x.size(); ++i)
        CHECK(key(x[i - 1]) < key(x[i]));
    CHECK(key(x[1]) == std::array<long, 4>{0, 0, 0, 1}); // (½,½,0) right after the origin
}

TEST_CASE("Periodic SC18 4x4x4: 18 bonds each, wrapped, listed once", "[lattice][periodic]") {
    const double d = 0.25;
    LatticeSpec s = cube_spec(LatticeType::SC18, d, 4 * d);
    s.periodic = {true, true, true};
    const ModelData m = build_lattice(s);
    check_structure(m);
    REQUIRE(m.particles.size() == 64);
    REQUIRE(m.bonds.size() == 9 * 64);
    for (int deg : degrees(m))
        REQUIRE(deg == 18);
    for (const auto& x : m.particles.position) {
        for (int k = 0; k < 3; ++k) {
            REQUIRE(x[k] >= 0);
            REQUIRE(x[k] < 4 * d);
        }
    }
    const auto brute = brute_pairs(m, periods_of(s), d * kSqrt2 * (1 + 1e-9), false);
    REQUIRE(m.bonds.pairs == brute);
    // Mixed: only x periodic, 4×3×3 sites.
    s.periodic = {true, false, false};
    s.box_max = {4 * d, 2 * d, 2 * d};
    const ModelData mixed = build_lattice(s);
    check_structure(mixed);
    REQUIRE(mixed.particles.size() == 36);
    REQUIRE(mixed.bonds.pairs == brute_pairs(mixed, periods_of(s), d * kSqrt2 * 1.000001, false));
}

TEST_CASE("Periodic periods: which are refused and why", "[lattice][periodic]") {
    const double d = 1.0;
    // SC18: longest bond d√2, so the period must be ≥ 2√2 d = 2.83 d: 3 d passes, 2 d and 1 d
    // are refused; a non-integer number of spacings is refused.
    for (int n : {1, 2}) {
        LatticeSpec s = cube_spec(LatticeType::SC18, d, n * d);
        s.periodic = {false, true, false};
        require_invalid(s, "twice the longest bond");
        require_invalid(s, "periodic[1]");
    }
    {
        LatticeSpec s = cube_spec(LatticeType::SC18, d, 3 * d);
        s.periodic = {true, true, true};
        const ModelData m = build_lattice(s);
        check_structure(m);
        REQUIRE(m.particles.size() == 27);
        REQUIRE(m.bonds.size() == 9 * 27);
        for (int deg : degrees(m))
            REQUIRE(deg == 18);
    }
    {
        LatticeSpec s = cube_spec(LatticeType::SC18, d, 3.5 * d);
        s.periodic = {true, false, false};
        require_invalid(s, "not a whole number");
        s.box_max[0] = 3 * d * (1 + 1e-12); // within the 1e-9 relative tolerance
        CHECK(build_lattice(s).particles.size() == 3 * 4 * 4);
        s.box_max[0] = 0; // zero period
        require_invalid(s, "periodic[0]");
    }
    // FCC12: longest bond d, cell a = d√2: 1 cell (1.41 d < 2 d) refused, 2 cells pass.
    {
        const double a = d * kSqrt2;
        LatticeSpec s = cube_spec(LatticeType::FCC12, d, a);
        s.periodic = {false, false, true};
        require_invalid(s, "twice the longest bond");
        s.box_max[2] = 1.5 * a;
        require_invalid(s, "not a whole number");
        s = cube_spec(LatticeType::FCC12, d, 2 * a);
        s.periodic = {true, true, true};
        const ModelData m = build_lattice(s);
        check_structure(m);
        REQUIRE(m.particles.size() == 32);
        REQUIRE(m.bonds.size() == 6 * 32);
        for (int deg : degrees(m))
            REQUIRE(deg == 12);
        REQUIRE(m.bonds.pairs == brute_pairs(m, periods_of(s), d * (1 + 1e-9), false));
    }
    // Random: longest bond < cutoff; the period must be ≥ 2 × cutoff.
    {
        LatticeSpec s = cube_spec(LatticeType::Random, d, 2 * d);
        s.periodic = {true, false, false};
        require_invalid(s, "twice the longest bond"); // 2 d < 2 × 1.5 d
        s.box_max[0] = 3 * d;                         // 3 d = 2 × 1.5 d: accepted
        CHECK_NOTHROW(build_lattice(s));
        s.cutoff = 1.6 * d; // 3 d < 3.2 d
        require_invalid(s, "twice the longest bond");
    }
}

TEST_CASE("Random: reproducible, cutoff respected, brute force agrees", "[lattice][random]") {
    const double d = 0.1;
    LatticeSpec s = cube_spec(LatticeType::Random, d, 5 * d);
    s.seed = 42;
    const ModelData m1 = build_lattice(s);
    const ModelData m2 = build_lattice(s);
    check_structure(m1);
    REQUIRE(m1.particles.size() == 216);
    CHECK(m1.particles.position == m2.particles.position);
    CHECK(m1.bonds.pairs == m2.bonds.pairs);
    s.seed = 43;
    const ModelData m3 = build_lattice(s);
    CHECK(m1.particles.position != m3.particles.position);

    const double cutoff = 1.5 * d;
    for (std::size_t i = 0; i < m1.particles.size(); ++i) {
        const Vec3& x = m1.particles.position[i];
        const auto c = site_index(x, s);
        for (int k = 0; k < 3; ++k) {
            // Within ±jitter·d of its unjittered site, which is the id's SC site.
            REQUIRE(std::abs(x[k] - c[k] * d) <= 0.25 * d * (1 + 1e-12));
        }
        CHECK(c[0] + 6 * (c[1] + 6 * c[2]) == static_cast<long>(i));
        CHECK(m1.particles.volume[i] == Approx(d * d * d));
        CHECK(m1.particles.radius[i] == Approx(d / 2));
    }
    // Actually jittered (not a plain SC lattice).
    CHECK(std::abs(m1.particles.position[7][0] - d * 1) > 1e-6 * d);
    for (const auto& b : m1.bonds.pairs) {
        REQUIRE(norm(separation(m1.particles.position[static_cast<std::size_t>(b[0])],
                                m1.particles.position[static_cast<std::size_t>(b[1])], {0, 0, 0})) <
                cutoff);
    }
    REQUIRE(m1.bonds.pairs == brute_pairs(m1, {0, 0, 0}, cutoff, true));

    // Explicit cutoff and zero jitter: exactly the SC-18 bonds for cutoff in (d√2, d√3).
    s.jitter = 0;
    s.cutoff = 1.6 * d;
    const ModelData plain = build_lattice(s);
    LatticeSpec sc = s;
    sc.type = LatticeType::SC18;
    CHECK(plain.bonds.pairs == build_lattice(sc).bonds.pairs);
}

TEST_CASE("Random periodic: minimum-image pairs, particles wrapped into the box",
          "[lattice][random][periodic]") {
    const double d = 1.0;
    LatticeSpec s = cube_spec(LatticeType::Random, d, 4 * d);
    s.box_min = {-2, -2, -2};
    s.box_max = {2, 2, 2};
    s.periodic = {true, true, false};
    s.jitter = 0.45;
    s.seed = 7;
    const ModelData m = build_lattice(s);
    check_structure(m);
    REQUIRE(m.particles.size() == 4 * 4 * 5);
    for (std::size_t i = 0; i < m.particles.size(); ++i) {
        const Vec3& x = m.particles.position[i];
        for (int k = 0; k < 2; ++k) {
            REQUIRE(x[k] >= -2);
            REQUIRE(x[k] < 2);
        }
        // Within ±jitter·d of its site (id order x fastest), up to a period.
        const auto id = static_cast<long>(i);
        const Vec3 site{-2.0 + static_cast<double>(id % 4), -2.0 + static_cast<double>(id / 4 % 4),
                        -2.0 + static_cast<double>(id / 16)}; // NOLINT(bugprone-integer-division)
        const Vec3 r = separation(site, x, periods_of(s));
        for (int k = 0; k < 3; ++k)
            REQUIRE(std::abs(r[k]) <= 0.45 * d * (1 + 1e-12));
    }
    const auto brute = brute_pairs(m, periods_of(s), 1.5 * d, true);
    REQUIRE(m.bonds.pairs == brute);
    // Same draws as the non-periodic box with the same sites: positions equal up to a period.
    LatticeSpec open = s;
    open.periodic = {false, false, false};
    open.box_max = {1, 1, 2};
    const ModelData o = build_lattice(open);
    REQUIRE(o.particles.size() == m.particles.size());
    for (std::size_t i = 0; i < m.particles.size(); ++i) {
        const Vec3 r = separation(o.particles.position[i], m.particles.position[i], {4, 4, 0});
        REQUIRE(norm(r) < 1e-12);
    }
    // Some bonds do wrap (their direct distance exceeds the cutoff).
    int wrapped = 0;
    for (const auto& b : m.bonds.pairs) {
        const double direct =
            norm(separation(m.particles.position[static_cast<std::size_t>(b[0])],
                            m.particles.position[static_cast<std::size_t>(b[1])], {0, 0, 0}));
        if (direct >= 1.5 * d)
            ++wrapped;
    }
    CHECK(wrapped > 0);
    // Period 6 d with 4 cells of 1.5 d per direction and a larger cutoff.
    s.box_min = {0, 0, 0};
    s.box_max = {6, 6, 6};
    s.periodic = {true, true, true};
    s.cutoff = 1.9;
    const ModelData big = build_lattice(s);
    check_structure(big);
    REQUIRE(big.bonds.pairs == brute_pairs(big, periods_of(s), 1.9, true));
}

TEST_CASE("Random: a hole does not move the other particles", "[lattice][random][regions]") {
    const double d = 1.0;
    LatticeSpec s = cube_spec(LatticeType::Random, d, 6 * d);
    s.seed = 2024;
    const ModelData full = build_lattice(s);
    Region hole;
    hole.shape = RegionShape::Sphere;
    hole.center = {3, 3, 3};
    hole.radius = 1.5;
    s.holes.push_back(hole);
    const ModelData holed = build_lattice(s);
    check_structure(holed);
    REQUIRE(holed.particles.size() < full.particles.size());
    std::map<std::array<long, 3>, Vec3> original;
    for (const auto& x : full.particles.position)
        original[site_index(x, s)] = x;
    REQUIRE(original.size() == full.particles.size());
    for (const auto& x : holed.particles.position) {
        const auto c = site_index(x, s);
        REQUIRE(original.count(c) == 1);
        REQUIRE(original[c] == x); // bit-identical
        // The hole is tested on the unjittered site.
        const double r = norm({c[0] - 3.0, c[1] - 3.0, c[2] - 3.0});
        REQUIRE(r > 1.5);
    }
    // Removed: exactly the sites within the sphere.
    std::size_t inside = 0;
    for (const auto& [c, x] : original) {
        if (norm({c[0] - 3.0, c[1] - 3.0, c[2] - 3.0}) <= 1.5)
            ++inside;
    }
    CHECK(holed.particles.size() == full.particles.size() - inside);
}

TEST_CASE("keep a cylinder (a disc) and cut holes", "[lattice][regions]") {
    const double d = 0.01;
    LatticeSpec s = cube_spec(LatticeType::SC18, d, 0);
    s.box_min = {-0.1, -0.1, 0};
    s.box_max = {0.1, 0.1, 0.02};
    Region disc;
    disc.shape = RegionShape::Cylinder;
    disc.axis = 2;
    disc.center = {0, 0, 0};
    disc.radius = 0.05;
    s.keep.push_back(disc);
    const ModelData m = build_lattice(s);
    check_structure(m);
    // Brute-force count of grid sites inside the disc.
    std::size_t expected = 0;
    for (int i = -10; i <= 10; ++i)
        for (int j = -10; j <= 10; ++j)
            if (i * i + j * j <= 25)
                expected += 3;
    REQUIRE(m.particles.size() == expected);
    for (const auto& x : m.particles.position) {
        REQUIRE(std::hypot(x[0], x[1]) <= 0.05 * (1 + 1e-9));
    }
    REQUIRE(m.bonds.pairs == brute_pairs(m, {0, 0, 0}, d * kSqrt2 * (1 + 1e-9), false));

    // A second keep region adds sites; a hole removes them.
    Region corner;
    corner.shape = RegionShape::Box;
    corner.min = {0.09, 0.09, 0};
    corner.max = {0.1, 0.1, 0.02};
    s.keep.push_back(corner);
    CHECK(build_lattice(s).particles.size() == expected + 4 * 3);
    Region slot;
    slot.shape = RegionShape::Box;
    slot.min = {-1, -0.001, -1};
    slot.max = {1, 0.001, 1}; // the y = 0 row
    s.holes.push_back(slot);
    const ModelData cut = build_lattice(s);
    check_structure(cut);
    CHECK(cut.particles.size() == expected + 12 - 11 * 3);
    for (const auto& x : cut.particles.position)
        CHECK(std::abs(x[1]) > 0.001);
}

TEST_CASE("Face regions refer to the box, not to the particles' bounds", "[lattice][regions]") {
    LatticeSpec s = cube_spec(LatticeType::SC18, 1.0, 4.0);
    Region left;
    left.shape = RegionShape::Box;
    left.min = {0, 0, 0};
    left.max = {2, 4, 4};
    s.keep.push_back(left); // particles span x ∈ [0, 2]
    Region top_x;
    top_x.shape = RegionShape::Face;
    top_x.axis = 0;
    top_x.side = +1; // the box's x = 4 face: holds no kept particle
    s.materials.push_back({top_x, 3});
    Region bottom_x = top_x;
    bottom_x.side = -1; // the x = 0 face
    s.materials.push_back({bottom_x, 2});
    const ModelData m = build_lattice(s);
    for (std::size_t i = 0; i < m.particles.size(); ++i) {
        const double x = m.particles.position[i][0];
        CHECK(m.particles.material[i] == (x < 0.5 ? 2 : 0));
    }
    // And as a hole: removes the box's max-x face (depth default d/2), not x = 2.
    s.keep.clear();
    s.materials.clear();
    s.holes.push_back(top_x);
    const ModelData h = build_lattice(s);
    CHECK(h.particles.size() == 4 * 5 * 5);
    for (const auto& x : h.particles.position)
        CHECK(x[0] < 3.5);
}

TEST_CASE("Material regions: later wins; interface rules for mixed bonds", "[lattice][materials]") {
    LatticeSpec s = cube_spec(LatticeType::SC18, 1.0, 4.0);
    s.default_material = 0;
    Region wide;
    wide.shape = RegionShape::Box;
    wide.min = {-1, -1, -1};
    wide.max = {2, 10, 10}; // x ≤ 2
    Region narrow = wide;
    narrow.max[0] = 1; // x ≤ 1
    s.materials = {{wide, 1}, {narrow, 2}};
    s.interfaces = {{1, 0, 5}}; // given in (1, 0) order: applies to (0, 1) bonds too
    const ModelData m = build_lattice(s);
    check_structure(m);
    auto expected_material = [](double x) { return x <= 1 ? 2 : x <= 2 ? 1 : 0; };
    for (std::size_t i = 0; i < m.particles.size(); ++i) {
        REQUIRE(m.particles.material[i] == expected_material(m.particles.position[i][0]));
    }
    std::set<std::pair<int, int>> seen;
    for (std::size_t k = 0; k < m.bonds.size(); ++k) {
        const int ma = m.particles.material[static_cast<std::size_t>(m.bonds.pairs[k][0])];
        const int mb = m.particles.material[static_cast<std::size_t>(m.bonds.pairs[k][1])];
        const auto lo = std::min(ma, mb), hi = std::max(ma, mb);
        seen.insert({lo, hi});
        int expected = lo == hi ? lo : (lo == 0 && hi == 1) ? 5 : lo; // rule, else the min
        REQUIRE(m.bonds.material[k] == expected);
    }
    CHECK(seen == std::set<std::pair<int, int>>{{0, 0}, {0, 1}, {1, 1}, {1, 2}, {2, 2}});

    // Reversed order: the wide region now wins everywhere it applies.
    s.materials = {{narrow, 2}, {wide, 1}};
    const ModelData r = build_lattice(s);
    for (std::size_t i = 0; i < r.particles.size(); ++i) {
        REQUIRE(r.particles.material[i] == (r.particles.position[i][0] <= 2 ? 1 : 0));
    }
    // No rule at all: min of the two.
    s.materials = {{wide, 1}, {narrow, 2}};
    s.interfaces.clear();
    const ModelData n = build_lattice(s);
    for (std::size_t k = 0; k < n.bonds.size(); ++k) {
        const int ma = n.particles.material[static_cast<std::size_t>(n.bonds.pairs[k][0])];
        const int mb = n.particles.material[static_cast<std::size_t>(n.bonds.pairs[k][1])];
        REQUIRE(n.bonds.material[k] == std::min(ma, mb));
    }
    // Random uses the unjittered site for materials too, and the same bond-material rule.
    LatticeSpec rs = s;
    rs.type = LatticeType::Random;
    rs.interfaces = {{2, 1, 7}};
    const ModelData rm = build_lattice(rs);
    for (std::size_t i = 0; i < rm.particles.size(); ++i) {
        const double site_x = static_cast<double>(site_index(rm.particles.position[i], rs)[0]);
        REQUIRE(rm.particles.material[i] == expected_material(site_x));
    }
    for (std::size_t k = 0; k < rm.bonds.size(); ++k) {
        const int ma = rm.particles.material[static_cast<std::size_t>(rm.bonds.pairs[k][0])];
        const int mb = rm.particles.material[static_cast<std::size_t>(rm.bonds.pairs[k][1])];
        const int want = ma == mb                                           ? ma
                         : (std::min(ma, mb) == 1 && std::max(ma, mb) == 2) ? 7
                                                                            : std::min(ma, mb);
        REQUIRE(rm.bonds.material[k] == want);
    }
}

TEST_CASE("bulk_cell values", "[lattice][bulk]") {
    const double d = 0.003;
    const auto sc = dlsm::bulk_cell(LatticeType::SC18, d);
    CHECK(sc.volume == Approx(d * d * d));
    CHECK(sc.sum_l2 == Approx(15 * d * d));
    const auto fcc = dlsm::bulk_cell(LatticeType::FCC12, d);
    CHECK(fcc.volume == Approx(d * d * d / kSqrt2));
    CHECK(fcc.sum_l2 == Approx(6 * d * d));
    // Consistent with the builders: bonds per interior particle × l² / 2.
    CHECK(sc.sum_l2 == Approx((6 * d * d + 12 * 2 * d * d) / 2));
    try {
        (void)dlsm::bulk_cell(LatticeType::Random, d);
        FAIL("Random has no closed-form bulk cell");
    } catch (const dlsm::Error& e) {
        CHECK(e.code() == dlsm::ErrorCode::InvalidConfig);
        CHECK(std::string(e.what()).find("random") != std::string::npos);
    }
    CHECK_THROWS_AS(dlsm::bulk_cell(LatticeType::SC18, 0), dlsm::Error);
}

TEST_CASE("Invalid specs are refused naming the field", "[lattice][errors]") {
    const LatticeSpec good = cube_spec(LatticeType::SC18, 1.0, 3.0);
    CHECK_NOTHROW(build_lattice(good));
    for (double bad : {0.0, -1.0, std::nan(""), HUGE_VAL}) {
        LatticeSpec s = good;
        s.spacing = bad;
        require_invalid(s, "spacing");
    }
    {
        LatticeSpec s = good;
        s.box_max[1] = -0.5;
        require_invalid(s, "box_max[1]");
        s = good;
        s.box_min[2] = std::nan("");
        require_invalid(s, "box_min[2]");
    }
    {
        LatticeSpec s = good;
        s.spacing = 1e-6; // 3e6³ sites
        require_invalid(s, "more than");
    }
    {
        LatticeSpec s = good;
        Region far;
        far.shape = RegionShape::Sphere;
        far.center = {100, 100, 100};
        far.radius = 1;
        s.keep.push_back(far);
        require_invalid(s, "keep/holes");
        s.keep.clear();
        s.holes.push_back(Region{}); // All
        require_invalid(s, "keep/holes");
    }
    {
        LatticeSpec s = good;
        s.type = LatticeType::Random;
        CHECK_NOTHROW(build_lattice(s));
        for (double c : {0.5, 1.0, -2.0}) {
            s.cutoff = c;
            require_invalid(s, "cutoff");
        }
        s.cutoff = 0;
        for (double j : {-0.1, 0.5, 0.7}) {
            s.jitter = j;
            require_invalid(s, "jitter");
        }
        s.jitter = 0.49;
        CHECK_NOTHROW(build_lattice(s));
    }
    {
        LatticeSpec s = good;
        s.default_material = -1;
        require_invalid(s, "default_material");
        s = good;
        s.materials.push_back({Region{}, -2});
        require_invalid(s, "materials[0]");
        s = good;
        s.interfaces = {{0, 1, 2}, {1, 0, 3}};
        require_invalid(s, "interfaces[1]");
        s.interfaces = {{1, 1, 2}};
        require_invalid(s, "interfaces[0]");
    }
}

TEST_CASE("SC18 1,000,000 particles", "[.slow][lattice]") {
    const double d = 0.001;
    const LatticeSpec s = cube_spec(LatticeType::SC18, d, 99 * d);
    const auto t0 = std::chrono::steady_clock::now();
    const ModelData m = build_lattice(s);
    const auto t1 = std::chrono::steady_clock::now();
    const double seconds = std::chrono::duration<double>(t1 - t0).count();
    std::cout << "SC18 build of " << m.particles.size() << " particles and " << m.bonds.size()
              << " bonds: " << seconds << " s\n";
    REQUIRE(m.particles.size() == 1000000);
    const std::size_t n = 100;
    REQUIRE(m.bonds.size() == 3 * n * n * (n - 1) + 6 * n * (n - 1) * (n - 1));
    CHECK(m.bonds.pairs.capacity() == 9 * n * n * n); // reserved once (9 per site), no regrowth
    CHECK(seconds < 10);

    LatticeSpec r = s;
    r.type = LatticeType::Random;
    const auto t2 = std::chrono::steady_clock::now();
    const ModelData rm = build_lattice(r);
    const auto t3 = std::chrono::steady_clock::now();
    std::cout << "Random build of " << rm.particles.size() << " particles and " << rm.bonds.size()
              << " bonds: " << std::chrono::duration<double>(t3 - t2).count() << " s\n";
}
