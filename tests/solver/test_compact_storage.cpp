// The solver's memory-saving forms give exactly what the plain ones do: PackedColumn
// (physics/packed_column.hpp, the model's bond columns; the cutter's partner differences) and
// ScalarField (physics/state.hpp, per-particle mass, volume, radius) return the values given and
// hold one value when every entry has it; reproducible_sums_of (physics/reduce.hpp) sums computed
// terms to the bits of the same terms stored.
#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <map>
#include <memory>
#include <random>
#include <vector>

#include <catch2/catch.hpp>

#include "dlsm/physics/local_model.hpp"
#include "dlsm/physics/packed_column.hpp"
#include "dlsm/physics/reduce.hpp"
#include "dlsm/physics/simulation.hpp"
#include "dlsm/physics/state.hpp"

#include "../support/same_bits.hpp"
#include "support.hpp"

using dlsm::physics::PackedColumn;

namespace {

template <class T> void check_holds(const PackedColumn<T>& c, const std::vector<T>& values) {
    REQUIRE(c.size() == values.size());
    for (std::size_t k = 0; k < values.size(); ++k) {
        INFO("entry " << k);
        CHECK(c[k] == values[k]);
    }
}

template <class T> PackedColumn<T> column_of(const std::vector<T>& values) {
    PackedColumn<T> c;
    c.reserve(values.size());
    for (T v : values)
        c.push_back(v);
    return c;
}

} // namespace

TEST_CASE("a packed column stores one value for all, 16 bits, or 32, and returns what was appended",
          "[physics][compact]") {
    using Form = PackedColumn<std::int32_t>::Form;
    SECTION("one material everywhere: no bytes per entry") {
        const std::vector<std::uint32_t> v(1000, 3u);
        const auto c = column_of(v);
        CHECK(c.form() == PackedColumn<std::uint32_t>::Form::Uniform);
        CHECK(c.bytes_per_entry() == 0);
        check_holds(c, v);
    }
    SECTION("differences within 16 bits, the extremes included") {
        const std::vector<std::int32_t> v{-10101, -10101, -1, 0, 32767, -32768, 7};
        const auto c = column_of(v);
        CHECK(c.form() == Form::Narrow);
        CHECK(c.bytes_per_entry() == 2);
        check_holds(c, v);
    }
    SECTION("a value past 16 bits widens the column, in each earlier form") {
        for (const std::vector<std::int32_t>& v :
             {std::vector<std::int32_t>{5, 5, 5, 40401},
              std::vector<std::int32_t>{5, -6, 7, -32769, 3}, std::vector<std::int32_t>{70000},
              std::vector<std::int32_t>{70000, 70000, 1}}) {
            const auto c = column_of(v);
            INFO("first " << v.front() << ", last " << v.back());
            CHECK(c.form() == (v.size() == 1 ? Form::Uniform : Form::Wide));
            check_holds(c, v);
        }
    }
    SECTION("unsigned: 65535 is narrow, 65536 is not") {
        const auto narrow = column_of(std::vector<std::uint32_t>{0, 65535});
        CHECK(narrow.form() == PackedColumn<std::uint32_t>::Form::Narrow);
        check_holds(narrow, {0, 65535});
        const auto wide = column_of(std::vector<std::uint32_t>{65535, 65536});
        CHECK(wide.form() == PackedColumn<std::uint32_t>::Form::Wide);
        check_holds(wide, {65535, 65536});
    }
    SECTION("append_to, take_wide and clear") {
        const std::vector<std::uint32_t> v{9, 1, 400, 2};
        auto c = column_of(v);
        std::vector<std::uint16_t> part;
        c.append_to(part, 1, 3);
        CHECK(part == std::vector<std::uint16_t>{1, 400});
        CHECK(c.take_wide() == v);
        CHECK(c.empty());
        CHECK(c.form() == PackedColumn<std::uint32_t>::Form::Uniform);
        c.push_back(4);
        check_holds(c, {4});
    }
}

TEST_CASE("a scalar field holds one value while every entry has its bits", "[physics][compact]") {
    using dlsm::physics::ScalarField;
    ScalarField f;
    f.assign(std::vector<double>(5, 1e-9));
    CHECK(f.is_uniform());
    CHECK(f.size() == 5);
    CHECK(f[4] == 1e-9);
    CHECK(f.max() == 1e-9);
    SECTION("growing with the same value stays uniform; another value expands it") {
        f.resize(8, 1e-9);
        CHECK(f.is_uniform());
        f.resize(10, 2e-9);
        CHECK_FALSE(f.is_uniform());
        CHECK(f[7] == 1e-9);
        CHECK(f[9] == 2e-9);
        CHECK(f.max() == 2e-9);
    }
    SECTION("setting an entry another value expands it, the others kept") {
        f.set(3, 1e-9);
        CHECK(f.is_uniform());
        f.set(3, 4e-9);
        CHECK_FALSE(f.is_uniform());
        std::vector<double> rows(4);
        f.copy_rows(1, rows);
        CHECK(rows == std::vector<double>{1e-9, 1e-9, 4e-9, 1e-9});
    }
    SECTION("-0 and +0 are different bits") {
        ScalarField z;
        z.assign({0.0, -0.0});
        CHECK_FALSE(z.is_uniform());
        CHECK(std::signbit(z[1]));
    }
    SECTION("values that differ are kept per entry") {
        ScalarField r;
        r.assign({3.0, 1.0, 2.0});
        CHECK_FALSE(r.is_uniform());
        CHECK(r.max() == 3.0);
        CHECK(r[1] == 1.0);
    }
}

TEST_CASE("sums of computed terms have the bits of the stored terms' sums", "[physics][compact]") {
    dlsm::physics::SelfComm comm;
    std::vector<std::vector<double>> cols(3);
    for (int i = 0; i < 5000; ++i) {
        cols[0].push_back(std::sin(0.37 * i) * std::pow(10.0, (i % 13) - 6));
        cols[1].push_back(1.0 / (i + 1));
        cols[2].push_back(0.0); // a column of zeros sums to 0
    }
    const std::vector<double> stored = dlsm::physics::reproducible_sums(comm, cols);
    std::size_t asked = 0;
    const std::vector<double> computed = dlsm::physics::reproducible_sums_of(
        comm, 3, cols[0].size(), [&](std::size_t c, std::size_t i) {
            ++asked;
            return cols[c][i];
        });
    REQUIRE(computed.size() == 3);
    CHECK(same_bits(computed, stored));
    CHECK(computed[2] == 0.0);
    CHECK(asked == 2 * 2 * cols[0].size() + cols[0].size()); // twice per term, once for zeros
    // a NaN term makes its sum NaN, in both forms
    cols[1][7] = std::nan("");
    const auto with_nan = dlsm::physics::reproducible_sums_of(
        comm, 2, cols[0].size(), [&](std::size_t c, std::size_t i) { return cols[c][i]; });
    CHECK(std::isnan(with_nan[1]));
    CHECK(std::isnan(dlsm::physics::reproducible_sums(comm, cols)[1]));
}

// The same column for the particles' periodic images and materials (one value each in a
// one-material model without periodicity) and the bond rows' explicit-entry index.
TEST_CASE("a uniform column of images or materials holds one value until an entry differs",
          "[physics][compact]") {
    using dlsm::physics::Image;
    dlsm::physics::UniformColumn<Image> image;
    CHECK(image.empty());
    image.resize(6, Image{0, 0, 0});
    CHECK(image.is_uniform());
    CHECK(image.size() == 6);
    image.set(2, Image{0, 0, 0});
    CHECK(image.is_uniform());
    image.set(4, Image{1, 0, -1});
    CHECK_FALSE(image.is_uniform());
    CHECK(image[4] == Image{1, 0, -1});
    CHECK(image[5] == Image{0, 0, 0});
    image.resize(8, Image{0, -1, 0});
    CHECK(image[7] == Image{0, -1, 0});

    dlsm::physics::UniformColumn<std::int32_t> material;
    material.assign({3, 3, 3});
    CHECK(material.is_uniform());
    CHECK(material.max() == 3);
    material.assign({3, 0, 7});
    CHECK_FALSE(material.is_uniform());
    CHECK(material.max() == 7);
    CHECK(material[1] == 0);
}

// SetupOptions: the step does not read the reference positions (but for the contact search
// between never-bonded particles), so a set-up told not to keep them frees them and the run is
// the same, bit for bit.
TEST_CASE("a set-up that does not keep the reference positions frees them and runs the same",
          "[physics][compact]") {
    using namespace dlsm;
    auto c = test::elastic_config(36e9, 0.2, 2450, 1e-3);
    c.materials[0].normal.type = LawType::Brittle;
    c.materials[0].normal.u_ult = 1e-7;
    c.boundaries.push_back(test::fixed("bottom", test::face(2, -1, 0.5e-3), {true, true, true}));
    c.boundaries.push_back(
        test::velocity("top", test::face(2, +1, 0.5e-3), {0.03, 0, 0.1}, {true, false, true}));
    const ModelData data = test::block(c, {6, 6, 8});
    physics::SelfComm comm;
    auto run = [&](bool keep, const ModelConfig& cfg) {
        physics::SetupOptions options;
        options.keep_reference_positions = keep;
        auto sim = std::make_unique<physics::Simulation>(cfg, physics::make_serial_model(cfg, data),
                                                         comm, options);
        for (int s = 0; s < 300; ++s)
            sim->step(s % 50 == 0);
        return sim;
    };
    const auto kept = run(true, c);
    const auto freed = run(false, c);
    CHECK(kept->particles().x0.size() == data.particles.id.size());
    CHECK(freed->particles().x0.empty());
    REQUIRE(kept->broken_bonds() > 0);
    CHECK(freed->broken_bonds() == kept->broken_bonds());
    const std::size_t n = kept->particles().n_owned;
    CHECK(std::memcmp(kept->particles().u.data(), freed->particles().u.data(), n * sizeof(Vec3)) ==
          0);
    CHECK(std::memcmp(kept->particles().v.data(), freed->particles().v.data(), n * sizeof(Vec3)) ==
          0);
    CHECK(same_bits(kept->history_row().values, freed->history_row().values));
    // the contact search reads them: kept whatever the options say
    ModelConfig with_search = c;
    with_search.solver.new_contacts = true;
    CHECK(run(false, with_search)->particles().x0.size() == data.particles.id.size());
}

// ExactSum (reduce.hpp): the record steps' energies are summed where the passes compute them,
// by whichever thread runs a particle, so only an exact sum gives the same bits on any layout.
TEST_CASE("an exact sum is exact, correctly rounded and independent of order and split",
          "[physics][compact]") {
    using dlsm::physics::ExactSum;
    auto sum = [](std::initializer_list<double> terms) {
        ExactSum s;
        for (double x : terms)
            s.add(x);
        return s.value();
    };
    const double big = std::ldexp(1.0, 1000), tiny = std::ldexp(1.0, -1074);
    CHECK(sum({big, 1.0, -big}) == 1.0);
    CHECK(sum({-big, -1.0, big}) == -1.0);
    CHECK(sum({1e308, 1e308, -1e308}) == 1e308); // no intermediate overflow
    CHECK(sum({tiny, tiny, tiny}) == 3 * tiny);  // subnormals, exactly
    CHECK(sum({}) == 0.0);
    CHECK(sum({0.5, -0.5}) == 0.0);
    // round to nearest, ties to even, with everything below the last kept bit counted
    const double half_ulp = std::ldexp(1.0, -53);
    CHECK(sum({1.0, half_ulp}) == 1.0);
    CHECK(sum({1.0, half_ulp, std::ldexp(1.0, -200)}) == std::nextafter(1.0, 2.0));
    CHECK(sum({-1.0, -half_ulp, -std::ldexp(1.0, -200)}) == std::nextafter(-1.0, -2.0));
    CHECK(sum({1.0, 3 * half_ulp}) == 1.0 + 4 * half_ulp); // tie between odd and even: even
    CHECK(sum({1e308, 1e308}) == std::numeric_limits<double>::infinity());
    CHECK(std::isnan(sum({1.0, std::numeric_limits<double>::infinity(), 2.0})));
    CHECK(std::isnan(sum({1.0, std::nan("")})));

    // Terms over 600 orders of magnitude with cancellations: forward, backward, and in 7
    // pieces merged in another order, all the same bits.
    std::vector<double> terms;
    for (int i = 0; i < 20000; ++i) {
        const double x = std::sin(0.37 * i) * std::pow(10.0, (i % 61) * 10 - 300);
        terms.push_back(x);
        if (i % 3 == 0)
            terms.push_back(-x * 0.999);
    }
    ExactSum forward, backward, merged;
    for (double x : terms)
        forward.add(x);
    for (auto it = terms.rbegin(); it != terms.rend(); ++it)
        backward.add(*it);
    std::vector<ExactSum> pieces(7);
    for (std::size_t i = 0; i < terms.size(); ++i)
        pieces[(i * 2654435761u) % 7].add(terms[i]);
    for (int p : {3, 0, 6, 1, 5, 2, 4})
        merged.merge(pieces[std::size_t(p)]);
    const double f = forward.value();
    CHECK(std::bit_cast<std::uint64_t>(f) == std::bit_cast<std::uint64_t>(backward.value()));
    CHECK(std::bit_cast<std::uint64_t>(f) == std::bit_cast<std::uint64_t>(merged.value()));
    // and the value of the fixed-point sums (n·2⁻⁹⁰ of the largest term)
    dlsm::physics::SelfComm comm;
    CHECK(f == Approx(dlsm::physics::reproducible_sum(comm, terms)).epsilon(1e-12));
    CHECK(f != 0.0);
    // exact_sums on one rank: the same values
    std::vector<ExactSum> both{forward, pieces[0]};
    const std::vector<double> out = dlsm::physics::exact_sums(comm, both);
    CHECK(out[0] == f);
    CHECK(out[1] == ExactSum(pieces[0]).value());
}

// The cutter's partner column (local_model.cpp): each copy's partner as the difference to its
// owner's id while every difference fits 32 bits, else the ids themselves — the same partners
// either way, in each row's partner-id order.
TEST_CASE("cut_model holds partners as differences, or as ids once one does not fit 32 bits",
          "[compact]") {
    using namespace dlsm;
    const ModelConfig c = test::elastic_config(1e9, 0.2, 2000, 1e-3);
    ModelData d = test::block(c, {4, 3, 3});
    for (const bool far : {false, true}) {
        INFO((far ? "ids 0 .. 17 and 3e9 + 18 .. 35" : "dense ids"));
        ModelData m = d;
        auto shift = [&](std::int64_t id) { return far && id >= 18 ? id + 3'000'000'000LL : id; };
        for (auto& id : m.particles.id)
            id = shift(id);
        for (auto& p : m.bonds.pairs)
            p = {shift(p[0]), shift(p[1])};
        std::map<std::int64_t, std::vector<std::int64_t>> expected;
        for (const auto& p : m.bonds.pairs) {
            expected[p[0]].push_back(p[1]);
            expected[p[1]].push_back(p[0]);
        }
        for (auto& [id, partners] : expected)
            std::sort(partners.begin(), partners.end());
        for (const std::array<int, 3> dims :
             {std::array<int, 3>{1, 1, 1}, std::array<int, 3>{2, 1, 1}}) {
            INFO("ranks " << dims[0]);
            const physics::Decomposition cut = physics::cut_model(c, m, dims);
            std::size_t rows = 0;
            for (const physics::LocalModel& lm : cut.ranks) {
                // a rank whose rows reach the far ids holds ids; the first rank (ids < 18) may not
                const bool ids = !lm.bond_partner.empty();
                CHECK((ids ? lm.bond_partner_delta.empty() : lm.bond_partner.empty()));
                for (std::size_t k = 0; k < lm.gid.size(); ++k, ++rows) {
                    std::vector<std::int64_t> got;
                    for (std::size_t e = lm.bond_offset[k]; e < lm.bond_offset[k + 1]; ++e) {
                        got.push_back(ids ? lm.bond_partner[e]
                                          : lm.gid[k] + lm.bond_partner_delta[e]);
                    }
                    INFO("particle " << lm.gid[k]);
                    CHECK(got == expected[lm.gid[k]]);
                }
            }
            CHECK(rows == m.particles.size());
            if (!far) {
                for (const physics::LocalModel& lm : cut.ranks)
                    CHECK(lm.bond_partner.empty());
            } else {
                CHECK(std::any_of(
                    cut.ranks.begin(), cut.ranks.end(),
                    [](const physics::LocalModel& lm) { return !lm.bond_partner.empty(); }));
            }
        }
    }
}

// W of the energy shear form is held as its symmetric part for every particle and its skew part
// only where A⁻¹ is anisotropic (ShearWField, state.hpp): with an isotropic A⁻¹ = a I the skew
// part of τ A⁻¹ is zero bit for bit, whatever τ.
TEST_CASE("the skew part of W is zero bit for bit where A⁻¹ is isotropic", "[physics][compact]") {
    using namespace dlsm::physics;
    std::mt19937_64 rng(11);
    std::uniform_real_distribution<double> r(-1, 1);
    const Sym6 iso{0.1 / 3, 0.1 / 3, 0.1 / 3, 0, 0, 0};
    const Sym6 aniso{0.1, 0.2, 0.3, 0.01, -0.02, 0.03};
    for (int trial = 0; trial < 1000; ++trial) {
        Sym6 tau;
        for (double& x : tau)
            x = r(rng) * std::ldexp(1.0, int(r(rng) * 40));
        const Mat3 w = product(tau, iso);
        CHECK(is_zero(skew_part(w)));
        // bit for bit, signed zeros included: NOLINTNEXTLINE(bugprone-suspicious-memory-comparison)
        CHECK(std::memcmp(from_parts(sym_part(w), skew_part(w)).data(), w.data(), sizeof w) == 0);
        // an anisotropic A⁻¹: S + K is W, and K a is the skew matrix times a
        const Mat3 wa = product(tau, aniso);
        const Mat3 back = from_parts(sym_part(wa), skew_part(wa));
        const Vec3 k = skew_part(wa);
        CHECK(!is_zero(k));
        const Vec3 a{r(rng), r(rng), r(rng)};
        const Vec3 ka = skew_mul(k, a);
        const Mat3 km = from_parts(Sym6{}, k);
        const Vec3 kma = mul(km, a);
        // (to round-off of the largest entry: S + K cancels where W_rc and W_cr differ in sign)
        double scale = 0;
        for (double x : wa)
            scale = std::max(scale, std::fabs(x));
        for (int c = 0; c < 9; ++c)
            CHECK(std::fabs(back[std::size_t(c)] - wa[std::size_t(c)]) <= 1e-15 * scale);
        for (int c = 0; c < 3; ++c)
            CHECK(std::fabs(ka[std::size_t(c)] - kma[std::size_t(c)]) <= 1e-15 * scale);
    }
}

TEST_CASE("a shear-state field numbers the skew slots of its held particles, then its ghosts",
          "[physics][compact]") {
    using namespace dlsm::physics;
    ShearWField w;
    w.assign(203, 200); // 200 owned, 3 ghosts
    for (std::size_t i : {3u, 64u, 65u, 130u, 199u})
        w.hold(i);
    w.renumber();
    CHECK(w.n_held == 5);
    CHECK(w.skew.size() == 3 * (5 + 3));
    std::vector<const double*> slots;
    for (std::size_t i = 0; i < w.size(); ++i) {
        const bool has = w.skew_of(i) != nullptr;
        CHECK(has == (i >= 200 || w.is_held(i)));
        if (has)
            slots.push_back(w.skew_of(i));
    }
    REQUIRE(slots.size() == 8);
    for (std::size_t k = 0; k < slots.size(); ++k)
        CHECK(slots[k] == w.skew.data() + 3 * k);
    const Mat3 m{1, 2, 3, 4, 5, 6, 7, 8, 9};
    w.set(64, m);
    w.set(200, m);
    w.set(5, m); // not held: its skew part is dropped, the symmetric part kept
    CHECK(w.get(64) == m);
    CHECK(w.get(200) == m);
    CHECK(w.sym_of(5) == sym_part(m));
    CHECK(is_zero(w.skew_value(5)));
}

// The shear force of the energy form is −∂E/∂u of the recorded strain energy, on the general
// loops and on the structured kernels (vector, scalar and the skew parts of the surface):
// E is quadratic in u for elastic springs, so a central difference gives its slope exactly.
TEST_CASE("the energy form's force is the gradient of the strain energy with W held as S + K",
          "[physics][compact]") {
    using namespace dlsm;
    auto c = test::elastic_config(36e9, 0.2, 2450, 1e-3);
    const ModelData data = test::block(c, {9, 10, 11});
    physics::SelfComm comm;
    for (bool structured : {true, false}) {
        INFO((structured ? "structured kernels" : "general loops"));
        physics::set_structured_kernels(structured);
        physics::Simulation sim(c, physics::make_serial_model(c, data), comm);
        physics::set_structured_kernels(true);
        auto& p = sim.particles();
        const std::size_t n = p.n_owned;
        std::size_t held = 0;
        for (std::size_t i = 0; i < n; ++i)
            held += p.shear_w.is_held(i) ? 1 : 0;
        CHECK(held > 0); // the surface
        if (structured) {
            CHECK(held < n); // not the interior
            CHECK(sim.structured_particles(2) > 0);
        }
        std::mt19937_64 rng(5);
        std::uniform_real_distribution<double> r(-1, 1);
        std::vector<Vec3> u0(n), e(n);
        for (std::size_t i = 0; i < n; ++i) {
            u0[i] = {1e-7 * r(rng), 1e-7 * r(rng), 1e-7 * r(rng)};
            e[i] = {r(rng), r(rng), r(rng)};
        }
        std::vector<Vec3> f;
        auto energy = [&](double h, bool keep_force) {
            for (std::size_t i = 0; i < n; ++i)
                p.u[i] = physics::operator+(u0[i], physics::operator*(h, e[i]));
            sim.step(true);
            if (keep_force)
                f.assign(p.f.begin(), p.f.begin() + std::ptrdiff_t(n));
            return sim.history_row().values[1]; // strain_energy
        };
        energy(0, true);
        bool any_skew = false;
        for (std::size_t i = 0; i < n; ++i)
            any_skew = any_skew || !physics::is_zero(p.shear_w.skew_value(i));
        CHECK(any_skew);
        const double h = 1e-7;
        const double slope = (energy(h, false) - energy(-h, false)) / (2 * h);
        double fe = 0;
        for (std::size_t i = 0; i < n; ++i)
            fe += physics::dot(f[i], e[i]);
        CHECK(std::fabs(slope + fe) <= 1e-9 * std::fabs(fe));
    }
}
