// The model builders of `dlsm model` (client/src/builders/) and the CLI's overwrite rule.
// Small versions only; full-size counts are checked from the grid functions without building.
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <set>
#include <string>
#include <vector>

#include <catch2/catch.hpp>

#include "builders/blast_tunnel.hpp"
#include "builders/box.hpp"
#include "builders/brazilian_disc.hpp"
#include "builders/grey_image.hpp"
#include "builders/tbm_cutter.hpp"
#include "builders/uniaxial_image.hpp"
#include "cli_support.hpp"
#include "commands.hpp"
#include "dlsm/model/model_data.hpp"

namespace fs = std::filesystem;
using namespace dlsm;
using namespace dlsm::builders;

namespace {

constexpr double kPi = 3.14159265358979323846;

const BoundaryConfig& boundary(const ModelConfig& c, const std::string& name) {
    for (const BoundaryConfig& b : c.boundaries) {
        if (b.name == name)
            return b;
    }
    FAIL("no boundary named " << name);
    throw std::logic_error("unreachable");
}

// Rows of the particles a boundary selects.
std::vector<std::size_t> selected(const BuiltModel& m, const std::string& name) {
    const BoundaryConfig& b = boundary(m.config, name);
    const ParticleSet& p = m.data.particles;
    const Bounds bounds = bounds_of(p);
    std::vector<std::size_t> rows;
    for (std::size_t k = 0; k < p.size(); ++k) {
        if (region_contains(b.region, p.position[k], bounds, m.config.lattice.spacing))
            rows.push_back(k);
    }
    return rows;
}

// Distinct values (rounded to 1e-9 m) of coordinate `axis` over `rows`.
std::set<long long> planes(const BuiltModel& m, const std::vector<std::size_t>& rows, int axis) {
    std::set<long long> out;
    for (std::size_t k : rows)
        out.insert(
            std::llround(m.data.particles.position[k][static_cast<std::size_t>(axis)] * 1e9));
    return out;
}

double extent(const BuiltModel& m, const std::vector<std::size_t>& rows, int axis) {
    double lo = 1e300, hi = -1e300;
    for (std::size_t k : rows) {
        lo = std::min(lo, m.data.particles.position[k][static_cast<std::size_t>(axis)]);
        hi = std::max(hi, m.data.particles.position[k][static_cast<std::size_t>(axis)]);
    }
    return hi - lo;
}

// A fresh empty folder under the temp directory.
fs::path temp_dir(const std::string& name) {
    fs::path dir = fs::temp_directory_path() / ("dlsm_test_builders_" + name);
    fs::remove_all(dir);
    fs::create_directories(dir);
    return dir;
}

void write_text(const fs::path& path, const std::string& text) {
    std::ofstream out(path, std::ios::binary);
    out << text;
}

std::string read_text(const fs::path& path) {
    std::ifstream in(path, std::ios::binary);
    return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

int run_cli(const std::vector<std::string>& args) {
    CLI::App app;
    client::configure_app(app);
    client::add_model_commands(app);
    client::add_validate_command(app);
    std::vector<const char*> argv{"dlsm"};
    for (const std::string& a : args)
        argv.push_back(a.c_str());
    return client::run_app(app, static_cast<int>(argv.size()), argv.data());
}

} // namespace

// ---------------------------------------------------------------------------------------------
TEST_CASE("grid helpers: centred axes and bands hold whole planes", "[builders]") {
    const GridAxis a = centred_axis(0, 0.4, 0.001, 2);
    CHECK(a.n == 400);
    CHECK(a.first == Approx(0.0005));
    CHECK(a.hi() == Approx(0.4));
    CHECK(centred_axis(0, 0.005, 0.005 / 0.9, 2).n == 2); // minimum layers
    // 12 mm band on a 1 mm grid centred on the slab: 12 sites, bounds half-way between sites.
    const auto b = band(a, 0.2, 0.012);
    CHECK(b[0] == Approx(0.194));
    CHECK(b[1] == Approx(0.206));
    // 5 mm grid: round(12/5) = 2 sites.
    const GridAxis c = centred_axis(0, 0.4, 0.005, 2);
    const auto b2 = band(c, 0.2, 0.012);
    CHECK((b2[1] - b2[0]) == Approx(0.010));
}

TEST_CASE("resolution: scale, spacing and a target particle count", "[builders]") {
    auto count = [](double d) { return std::pow(std::round(0.1 / d), 3); };
    CHECK(resolve_spacing({}, 0.01, count) == 0.01);
    Resolution scale;
    scale.scale = 0.5;
    CHECK(resolve_spacing(scale, 0.01, count) == Approx(0.02));
    Resolution n;
    n.particles = 1000;
    CHECK(count(resolve_spacing(n, 0.01, count)) == 1000);
    Resolution both;
    both.scale = 1;
    both.spacing = 0.1;
    CHECK_THROWS_AS(resolve_spacing(both, 0.01, count), Error);
    Resolution bad;
    bad.scale = -1;
    CHECK_THROWS_WITH(resolve_spacing(bad, 0.01, count), Catch::Contains("--scale"));
}

// ---------------------------------------------------------------------------------------------
TEST_CASE("box: default tension bar", "[builders][box]") {
    const BuiltModel m = build_box(BoxOptions{});
    REQUIRE_NOTHROW(validate_model(m.config, m.data));
    CHECK(m.data.particles.size() == 10u * 10u * 40u);
    CHECK(m.config.lattice.spacing == 1e-3);
    const BoundaryConfig& top = boundary(m.config, "top");
    const BoundaryConfig& bottom = boundary(m.config, "bottom");
    CHECK(top.type == BoundaryType::Velocity);
    CHECK(bottom.type == BoundaryType::Fixed);
    CHECK(bottom.components == std::array<bool, 3>{false, false, true});
    const auto top_rows = selected(m, "top");
    CHECK(top_rows.size() == 100);
    CHECK(planes(m, top_rows, 2).size() == 1);
    CHECK(selected(m, "bottom").size() == 100);
    // Stress and strain columns: area = cross-section, gauge = distance between platen layers.
    REQUIRE(top.area);
    REQUIRE(top.gauge_length);
    CHECK(*top.area == Approx(1e-4));
    CHECK(*top.gauge_length == Approx(0.039));
    CHECK(top.velocity[2] == Approx(1.0 * 0.039)); // strain rate 1/s, pulling up
    // The bar breaks within its default run: the nominal strain at the end is well past the
    // failure strain u*/d of a brittle SC-18 bond.
    const MaterialConfig& rock = m.config.materials.at(0);
    CHECK(rock.normal.type == LawType::Brittle);
    CHECK(rock.normal.u_ult == Approx(10e6 * 1e-3 / 36e9));
    REQUIRE(m.config.solver.duration);
    const double end_strain = top.velocity[2] * *m.config.solver.duration / *top.gauge_length;
    CHECK(end_strain >= 1.9 * rock.normal.u_ult / m.config.lattice.spacing);
    // A run of seconds: a few thousand steps.
    CHECK(steps_estimate(m.config) < 20000);
}

TEST_CASE("box: cells, lattices and material boxes", "[builders][box]") {
    BoxOptions o;
    o.cells = std::array<std::int64_t, 3>{4, 5, 6};
    o.load = UniaxialLoad::None;
    const BuiltModel sc = build_box(o);
    CHECK(sc.data.particles.size() == 4u * 5u * 6u);
    CHECK(sc.config.boundaries.empty());

    o.lattice = LatticeType::FCC12;
    o.cells = std::array<std::int64_t, 3>{6, 6, 6};
    const BuiltModel fcc = build_box(o);
    CHECK(fcc.data.particles.size() == 108); // even index sums of a 6³ grid
    o.lattice = LatticeType::Random;
    o.load = UniaxialLoad::Compression;
    const BuiltModel rnd = build_box(o);
    CHECK(rnd.data.particles.size() == 216);
    CHECK(selected(rnd, "top").size() == 36); // the jittered top layer, no more
    CHECK(boundary(rnd.config, "top").velocity[2] < 0);

    BoxOptions b;
    b.material_boxes.push_back(parse_material_box("0,0,0.02,0.01,0.01,0.04:18e9::2000"));
    const BuiltModel two = build_box(b);
    REQUIRE(two.config.materials.size() == 2);
    CHECK(two.config.materials[1].youngs_modulus == 18e9);
    CHECK(two.config.materials[1].poisson_ratio == 0.2); // kept from the base material
    CHECK(two.config.materials[1].density == 2000);
    std::size_t upper = 0;
    for (std::size_t k = 0; k < two.data.particles.size(); ++k) {
        const bool inside = two.data.particles.position[k][2] >= 0.02;
        CHECK(two.data.particles.material[k] == (inside ? 1 : 0));
        upper += inside;
    }
    CHECK(upper == 10u * 10u * 20u);
    // Bonds joining the two materials belong to the box.
    std::size_t joining = 0;
    for (std::size_t k = 0; k < two.data.bonds.size(); ++k) {
        const auto& pr = two.data.bonds.pairs[k];
        const auto ma = two.data.particles.material[static_cast<std::size_t>(pr[0])];
        const auto mb = two.data.particles.material[static_cast<std::size_t>(pr[1])];
        if (ma != mb) {
            ++joining;
            CHECK(two.data.bonds.material[k] == 1);
        }
    }
    CHECK(joining > 0);
    CHECK_THROWS_WITH(parse_material_box("0,0,0,1,1:1e9"), Catch::Contains("6 comma-separated"));
    BoxOptions outside;
    outside.material_boxes.push_back(parse_material_box("1,1,1,2,2,2"));
    CHECK_THROWS_WITH(build_box(outside), Catch::Contains("selects no particle"));
    BoxOptions poisson;
    poisson.material.poisson_ratio = 0.3;
    CHECK_THROWS_WITH(build_box(poisson), Catch::Contains("--poisson-ratio 0.3"));
}

// ---------------------------------------------------------------------------------------------
TEST_CASE("brazilian disc: particle counts of the paper's models", "[builders][disc]") {
    const BrazilianDiscOptions o;
    for (const std::int64_t n : kDiscPaperParticles) {
        Resolution r;
        r.particles = n;
        const double d =
            resolve_spacing(r, kDiscSpacing, [&](double s) { return brazilian_disc_count(o, s); });
        CHECK(std::abs(brazilian_disc_count(o, d) - static_cast<double>(n)) <
              0.01 * static_cast<double>(n));
        // N ≈ (π/4 D² t) / d³
        CHECK(
            d ==
            Approx(std::cbrt(kPi / 4 * 0.05 * 0.05 * 0.01 / static_cast<double>(n))).epsilon(0.02));
    }
}

TEST_CASE("brazilian disc: small version, platens and the tensile-stress area",
          "[builders][disc]") {
    BrazilianDiscOptions o;
    o.resolution.particles = 2445;
    const BuiltModel m = build_brazilian_disc(o);
    REQUIRE_NOTHROW(validate_model(m.config, m.data));
    const double d = m.config.lattice.spacing;
    CHECK(static_cast<double>(m.data.particles.size()) == brazilian_disc_count(o, d));
    CHECK(std::abs(static_cast<double>(m.data.particles.size()) - 2445.0) < 25);
    // Every particle inside the disc, axis along y.
    for (const Vec3& x : m.data.particles.position)
        CHECK(x[0] * x[0] + x[2] * x[2] <= 0.025 * 0.025 * (1 + 1e-9));
    const auto top = selected(m, "top");
    const auto bottom = selected(m, "bottom");
    CHECK(top.size() == bottom.size());
    CHECK(!top.empty());
    // A flat cap: one or two rows; its widest row at least the platen width.
    const auto rows = planes(m, top, 2);
    CHECK((rows.size() == 1 || rows.size() == 2));
    CHECK(extent(m, top, 0) + d >= o.platen_width - 1e-12);
    CHECK(extent(m, top, 0) < 0.5 * o.diameter); // a cap, not half the disc
    for (std::size_t k : top)
        CHECK(m.data.particles.position[k][2] > 0.02);
    // Moving towards the centre; stress column = 2P/(π D t).
    const BoundaryConfig& t = boundary(m.config, "top");
    const BoundaryConfig& b = boundary(m.config, "bottom");
    CHECK(t.velocity[2] == Approx(-0.025));
    CHECK(b.velocity[2] == Approx(0.025));
    const double thickness = static_cast<double>(planes(m, top, 1).size()) * d;
    REQUIRE(t.area);
    CHECK(*t.area == Approx(kPi * 0.05 * thickness / 2));
    CHECK(*t.gauge_length == Approx(0.025));
    CHECK(m.config.materials[0].youngs_modulus == 36e9);
    CHECK(m.config.materials[0].poisson_ratio == 0.2);
    CHECK(m.config.materials[0].density == 2450);
}

// ---------------------------------------------------------------------------------------------
TEST_CASE("tbm cutter: full-size grid and a small slab", "[builders][tbm]") {
    TbmCutterOptions o;
    const auto full = tbm_cutter_grid(o, kTbmSpacing);
    CHECK(full[0].n == 400);
    CHECK(full[1].n == 5);
    CHECK(full[2].n == 200);
    CHECK(full[0].n * full[1].n * full[2].n == 400000);

    o.resolution.scale = kTbmSmallScale;
    o.run.duration = kTbmSmallDuration;
    const BuiltModel m = build_tbm_cutter(o);
    REQUIRE_NOTHROW(validate_model(m.config, m.data));
    CHECK(m.data.particles.size() == 80u * 2u * 40u);
    const double d = m.config.lattice.spacing;
    CHECK(d == Approx(0.005));
    // dt scales with the spacing and stays below the stable limit.
    REQUIRE(m.config.solver.dt);
    CHECK(*m.config.solver.dt == Approx(1e-7 * 5));
    CHECK(*m.config.solver.dt < critical_dt_estimate(m.config));
    CHECK(m.config.materials[0].normal.u_ult == Approx(1.3e-6 * 5)); // 52 MPa kept
    // Fixed faces in their normal directions.
    CHECK(boundary(m.config, "left").components == std::array<bool, 3>{true, false, false});
    CHECK(boundary(m.config, "right").components == std::array<bool, 3>{true, false, false});
    CHECK(boundary(m.config, "base").components == std::array<bool, 3>{false, false, true});
    CHECK(boundary(m.config, "front").components == std::array<bool, 3>{false, true, false});
    CHECK(selected(m, "left").size() == 2u * 40u);
    CHECK(selected(m, "base").size() == 80u * 2u);
    const BoundaryConfig& cutter = boundary(m.config, "cutter");
    CHECK(cutter.velocity[2] == -100);
    CHECK(cutter.end == Approx(0.01));
}

TEST_CASE("tbm cutter: the cutter strip is 12 mm wide at 1 mm spacing", "[builders][tbm]") {
    TbmCutterOptions o;
    o.size = {0.06, 0.005, 0.03}; // a narrow slab at the paper's spacing
    o.run.steps = 10;
    const BuiltModel m = build_tbm_cutter(o);
    REQUIRE_NOTHROW(validate_model(m.config, m.data));
    CHECK(m.data.particles.size() == 60u * 5u * 30u);
    const auto strip = selected(m, "cutter");
    CHECK(strip.size() == 12u * 5u); // 12 columns × 5 layers, top row only
    CHECK(planes(m, strip, 0).size() == 12);
    CHECK(planes(m, strip, 2).size() == 1);
    CHECK(extent(m, strip, 0) + 1e-3 == Approx(0.012)); // 12 cells of 1 mm
    double mean_x = 0;
    for (std::size_t k : strip)
        mean_x += m.data.particles.position[k][0];
    CHECK(mean_x / static_cast<double>(strip.size()) == Approx(0.03)); // centred
    for (std::size_t k : strip)
        CHECK(m.data.particles.position[k][2] == Approx(0.0295));
}

// ---------------------------------------------------------------------------------------------
TEST_CASE("grey images: PGM P2, P5 and 16-bit, PNG, and errors", "[builders][image]") {
    const GreyImage plain = parse_pgm("P2\n# comment\n2 2\n15\n0 15\n# inside\n 5 10\n", "a");
    CHECK(plain.width == 2);
    CHECK(plain.height == 2);
    CHECK(plain.pixels == std::vector<std::uint8_t>{0, 255, 85, 170});
    const std::string p5 = std::string("P5 3 1 255\n") + '\x00' + '\x80' + '\xff';
    CHECK(parse_pgm(p5, "b").pixels == std::vector<std::uint8_t>{0, 128, 255});
    const std::string p16 = std::string("P5\n1 1\n65535\n") + '\xff' + '\xff';
    CHECK(parse_pgm(p16, "c").pixels == std::vector<std::uint8_t>{255});
    CHECK_THROWS_WITH(parse_pgm("P2 2 2 255 1 2 3", "d"), Catch::Contains("sample"));
    CHECK_THROWS_WITH(parse_pgm("P2 1 1 10 11", "e"), Catch::Contains("exceeds maxval"));
    CHECK_THROWS_WITH(parse_pgm("P5 2 2 255\n12", "f"), Catch::Contains("truncated"));
    // The shipped example: the PNG is the same picture as the PGM.
    const fs::path examples = fs::path(DLSM_SOURCE_DIR) / "examples" / "uniaxial-image";
    const GreyImage pgm = read_grey_image(examples / "granite.pgm");
    const GreyImage png = read_grey_image(examples / "granite.png");
    CHECK(pgm.width == 48);
    CHECK(png.width == pgm.width);
    CHECK(png.height == pgm.height);
    CHECK(png.pixels == pgm.pixels);
    const fs::path dir = temp_dir("image_errors");
    write_text(dir / "x.pgm", "hello");
    CHECK_THROWS_WITH(read_grey_image(dir / "x.pgm"), Catch::Contains("not a PGM"));
    CHECK_THROWS_AS(read_grey_image(dir / "missing.pgm"), Error);
}

TEST_CASE("minerals: table parsing and coverage", "[builders][image]") {
    const auto m = parse_minerals("0-99:quartz:50e9:0.2,100-255:feldspar::::1e-9");
    REQUIRE(m.size() == 2);
    CHECK(m[0].name == "quartz");
    CHECK(m[0].grey_max == 99);
    CHECK(*m[0].youngs_modulus == 50e9);
    CHECK(*m[0].poisson_ratio == 0.2);
    CHECK(!m[0].density);
    CHECK(*m[1].u_ult == 1e-9);
    CHECK_THROWS_WITH(parse_minerals("0-99:a,101-255:b"), Catch::Contains("grey level 100"));
    CHECK_THROWS_WITH(parse_minerals("0-128:a,128-255:b"), Catch::Contains("in both"));
    const auto j = parse_minerals_json(
        R"({"minerals": [{"grey": [0, 127], "name": "a"}, {"grey": [128, 255], "name": "b",
            "youngs_modulus": 7e10}]})",
        "m.json");
    CHECK(j.size() == 2);
    CHECK(*j[1].youngs_modulus == 7e10);
    CHECK_THROWS_WITH(parse_minerals_json(R"([{"grey": [0, 255], "name": "a", "E": 1}])", "m"),
                      Catch::Contains("unknown key"));
}

TEST_CASE("uniaxial image: pixels to minerals, interface bonds", "[builders][image]") {
    // A 4 × 4 picture, one particle column per pixel (width = 4 d). Row 0 is the top.
    const fs::path dir = temp_dir("image_map");
    write_text(dir / "four.pgm", "P2\n4 4\n255\n"
                                 "0 0 200 200\n"
                                 "0 0 200 200\n"
                                 "10 250 10 250\n"
                                 "127 128 127 128\n");
    UniaxialImageOptions o;
    o.image = dir / "four.pgm";
    o.resolution.spacing = 1e-5;
    o.width = 4e-5;
    o.thickness = 2e-5;
    o.run.steps = 10;
    const BuiltModel m = build_uniaxial_image(o);
    REQUIRE_NOTHROW(validate_model(m.config, m.data));
    REQUIRE(m.data.particles.size() == 4u * 2u * 4u);
    const int expected[4][4] = {{0, 0, 1, 1}, {0, 0, 1, 1}, {0, 1, 0, 1}, {0, 1, 0, 1}};
    const ParticleSet& p = m.data.particles;
    for (std::size_t k = 0; k < p.size(); ++k) {
        const auto column = static_cast<int>(std::floor(p.position[k][0] / 1e-5));
        const auto z_index = static_cast<int>(std::floor(p.position[k][2] / 1e-5));
        const int image_row = 3 - z_index;
        INFO("particle " << k << " column " << column << " row " << image_row);
        CHECK(p.material[k] == expected[image_row][column]);
    }
    // Materials: dark, light, and the interface material between them.
    REQUIRE(m.config.materials.size() == 3);
    CHECK(m.config.materials[0].name == "dark");
    CHECK(m.config.materials[1].name == "light");
    const MaterialConfig& inter = m.config.materials[2];
    CHECK(inter.normal.type == LawType::Brittle);
    CHECK(inter.normal.u_ult == Approx(2.0e-10 * 1e-5 / 5e-6));
    CHECK(m.config.materials[0].normal.u_ult == Approx(2.0e-9 * 1e-5 / 5e-6));
    std::size_t interface_bonds = 0;
    for (std::size_t k = 0; k < m.data.bonds.size(); ++k) {
        const auto& pr = m.data.bonds.pairs[k];
        const int ma = p.material[static_cast<std::size_t>(pr[0])];
        const int mb = p.material[static_cast<std::size_t>(pr[1])];
        CHECK(m.data.bonds.material[k] == (ma == mb ? ma : 2));
        interface_bonds += ma != mb;
    }
    CHECK(interface_bonds > 0);
    // Platens apart at ±v, strain over half the gauge.
    const BoundaryConfig& top = boundary(m.config, "top");
    const BoundaryConfig& bottom = boundary(m.config, "bottom");
    CHECK(top.velocity[2] == Approx(1e-5));
    CHECK(bottom.velocity[2] == Approx(-1e-5));
    CHECK(*top.gauge_length == Approx(1.5e-5));
    CHECK(*top.area == Approx(4e-5 * 2e-5));
    CHECK(selected(m, "top").size() == 8);

    // A one-mineral table: no interface material at all.
    o.minerals = parse_minerals("0-255:rock");
    const BuiltModel one = build_uniaxial_image(o);
    CHECK(one.config.materials.size() == 1);
}

TEST_CASE("uniaxial image: the shipped example, small and full-size grids", "[builders][image]") {
    UniaxialImageOptions o;
    o.image = fs::path(DLSM_SOURCE_DIR) / "examples" / "uniaxial-image" / "granite.pgm";
    const auto full = uniaxial_image_grid(o, 48, 48, kImageSpacing);
    CHECK(full[0].n * full[1].n * full[2].n == 200000); // the paper's 200,000
    o.resolution.scale = kImageSmallScale;
    o.platen_velocity = kImageSmallVelocity;
    o.load = UniaxialLoad::Compression;
    const BuiltModel m = build_uniaxial_image(o);
    REQUIRE_NOTHROW(validate_model(m.config, m.data));
    CHECK(m.data.particles.size() == 20u * 5u * 20u);
    CHECK(boundary(m.config, "top").velocity[2] < 0);
    CHECK(steps_estimate(m.config) < 50000);
}

// ---------------------------------------------------------------------------------------------
TEST_CASE("blast tunnel: full-size grid and a small model", "[builders][blast]") {
    BlastTunnelOptions o;
    const auto full = blast_tunnel_grid(o, kBlastSpacing);
    CHECK(full[0].n == 400);
    CHECK(full[1].n == 16);
    CHECK(full[2].n == 400);

    o.resolution.scale = kBlastSmallScale;
    o.weak_ratio = 0.1;
    const BuiltModel m = build_blast_tunnel(o);
    REQUIRE_NOTHROW(validate_model(m.config, m.data));
    const ParticleSet& p = m.data.particles;
    // Tunnel: no particle within 3 m of (30, 22); 2 layers × the sites of the 6 m circle gone.
    std::size_t hole_sites = 0;
    for (int i = 0; i < 50; ++i)
        for (int k = 0; k < 50; ++k) {
            const double x = i + 0.5 - 30, z = k + 0.5 - 22;
            hole_sites += x * x + z * z <= 9 + 1e-9;
        }
    CHECK(p.size() == 50u * 2u * 50u - 2u * hole_sites);
    for (const Vec3& x : p.position)
        CHECK((x[0] - 30) * (x[0] - 30) + (x[2] - 22) * (x[2] - 22) > 9);
    // Weak layer: one plane of 1 m particles at x = 20 ± 0.5, E × ratio, same u*.
    REQUIRE(m.config.materials.size() == 2);
    CHECK(m.config.materials[1].youngs_modulus == Approx(74e9 * 0.1));
    CHECK(m.config.materials[1].normal.u_ult == m.config.materials[0].normal.u_ult);
    CHECK(m.config.materials[0].normal.u_ult == Approx(2.5e-5 * 8));
    std::set<long long> layer_x;
    for (std::size_t k = 0; k < p.size(); ++k) {
        if (p.material[k] == 1)
            layer_x.insert(std::llround(p.position[k][0] * 1e9));
    }
    CHECK(layer_x.size() == 1);
    // Charge: left face, 4 planes between z = 20 and 24 m, both y layers.
    const auto charge = selected(m, "charge");
    CHECK(charge.size() == 4u * 2u);
    for (std::size_t k : charge) {
        CHECK(p.position[k][0] == Approx(0.5));
        CHECK(p.position[k][2] > 20);
        CHECK(p.position[k][2] < 24);
    }
    const BoundaryConfig& pulse = boundary(m.config, "charge");
    CHECK(pulse.type == BoundaryType::Pressure);
    CHECK(pulse.pressure.value == std::vector<double>{0, 30.23e6, 0});
    CHECK(pulse.pressure.t == std::vector<double>{0, 0.5e-3, 2.5e-3});
    CHECK(pulse.normal[0] == Approx(-1));
    // Viscous faces, plane strain, and the rest of the left face does not overlap the charge.
    for (const char* name : {"right", "top", "bottom", "left_lower", "left_upper"})
        CHECK(boundary(m.config, name).type == BoundaryType::Viscous);
    CHECK(selected(m, "left_lower").size() + selected(m, "left_upper").size() + charge.size() ==
          50u * 2u);
    CHECK(boundary(m.config, "front").components == std::array<bool, 3>{false, true, false});
    REQUIRE(m.config.output.probes.size() == 2);
    CHECK(m.config.output.probes[0].name == "ppv");
    CHECK(m.config.output.probes[0].position[0] > 20.5);
    CHECK(m.config.output.probes[0].position[0] < 27);
}

// ---------------------------------------------------------------------------------------------
TEST_CASE("run control: dt above the stable limit is refused", "[builders]") {
    TbmCutterOptions o;
    o.resolution.scale = kTbmSmallScale;
    o.run.dt = 2e-6; // limit at 5 mm ≈ 1.17e-6 s
    CHECK_THROWS_WITH(build_tbm_cutter(o), Catch::Contains("above the stable time step"));
    BoxOptions b;
    b.run.frames = 10;
    b.run.steps = 1000;
    CHECK(build_box(b).config.output.frame_interval == 100);
}

TEST_CASE("cli: model folders are not overwritten without --force", "[builders][cli]") {
    const fs::path dir = temp_dir("cli");
    const fs::path out = dir / "bar";
    fs::create_directories(out);
    write_text(out / "notes.txt", "keep me");
    CHECK(run_cli({"model", "box", "--cells", "3", "3", "3", "-o", out.string()}) ==
          client::kExitBadInput);
    CHECK(!fs::exists(out / kModelJson));
    CHECK(read_text(out / "notes.txt") == "keep me");
    CHECK(run_cli({"model", "box", "--cells", "3", "3", "3", "-o", out.string(), "--force"}) ==
          client::kExitOk);
    CHECK(fs::exists(out / kModelJson));
    CHECK(fs::exists(out / kParticlesH5));
    CHECK(read_text(out / "notes.txt") == "keep me");
    CHECK(run_cli({"validate", out.string()}) == client::kExitOk);
    CHECK(run_cli({"validate", out.string(), "--json"}) == client::kExitOk);
    // A missing folder is created; bad option values are bad input (2).
    CHECK(run_cli({"model", "box", "--cells", "3", "3", "3", "-o", (dir / "new").string()}) ==
          client::kExitOk);
    CHECK(run_cli({"model", "box", "--scale", "-1", "-o", (dir / "x").string()}) ==
          client::kExitBadInput);
    CHECK(run_cli({"model", "box", "--law", "plastic", "-o", (dir / "x").string()}) ==
          client::kExitBadInput);
    CHECK(run_cli({"model", "box", "--nu", "0.3", "-o", (dir / "x").string()}) ==
          client::kExitBadInput);
    CHECK(!fs::exists(dir / "x" / kModelJson));
    // An invalid model folder is reported with exit code 2.
    write_text(out / kModelJson, "{\"format\": \"dlsm-model\"}");
    CHECK(run_cli({"validate", out.string()}) == client::kExitBadInput);
    CHECK(run_cli({"validate", out.string(), "--json"}) == client::kExitBadInput);
}

TEST_CASE("resolution: a count below the builder's minimum is refused", "[builders]") {
    BoxOptions o;
    o.resolution.particles = 3; // the smallest box has 2 × 2 × 2 planes
    CHECK_THROWS_WITH(build_box(o), Catch::Contains("smallest model"));
    o.resolution.particles = 8;
    CHECK(build_box(o).data.particles.size() == 8);
}

// Quantities in the builders' and validate's summaries (issue 25, units): engineering prefixes
// where a person expects them, SI as given elsewhere, plurals right.
TEST_CASE("quantities read as a geomechanics user writes them", "[builders][units]") {
    using dlsm::builders::count;
    using dlsm::builders::quantity;
    CHECK(quantity(3.6e10, "Pa") == "36 GPa");
    CHECK(quantity(8.9e6, "Pa") == "8.9 MPa");
    CHECK(quantity(0.000555556, "s") == "556 µs");
    CHECK(quantity(1.30437e-07, "s") == "130 ns");
    CHECK(quantity(0.001, "m") == "1 mm");
    CHECK(quantity(0.0396, "m/s") == "39.6 mm/s");
    CHECK(quantity(5570, "m/s") == "5.57 km/s");
    CHECK(quantity(1500, "s") == "1500 s"); // no "ks"
    CHECK(quantity(-2.5e-3, "m") == "-2.5 mm");
    CHECK(quantity(0, "Pa") == "0 Pa");
    CHECK(quantity(1, "1/s") == "1 1/s");
    CHECK(quantity(999.96e-6, "s") == "1000 µs"); // rounding at the prefix's edge, no "1e+03"
    CHECK(count(1, "material", "materials") == "1 material");
    CHECK(count(2, "material", "materials") == "2 materials");
}
