// The structured SC-18 kernels (solver/physics/src/structured.cpp) against the general bond
// loops: the same brittle fracture run with each must end in the same bits (displacement,
// velocity, strain, energy-form W) and the same broken bonds, in the pairwise shear form and
// with the shear spring off; in the energy form, where regular particles take the regular form
// of τ, the same broken bonds and u to rounding. The run breaks bonds and lets broken bonds close
// again as contacts, so the kernels' breaking, contact and broken-bond branches are all exercised.
// The interior's vector kernels run once per instruction set this CPU has (AVX-512, AVX2, the
// default set) and once replaced by the scalar structured kernels ("none"): every one must give
// those bits.
#include <algorithm>
#include <cmath>
#include <span>
#include <stdexcept>
#include <string>

#include <catch2/catch.hpp>

#include "dlsm/base/error.hpp"

#include "../support/same_bits.hpp"
#include "support.hpp"

using namespace dlsm;
using namespace dlsm::physics;
using dlsm::test::SerialRun;

namespace {

struct Outcome {
    std::vector<Vec3> u, v;
    std::vector<Sym6> strain;
    bool strain_stored = true;     // the step kept ε (not with normal springs only)
    std::vector<Sym6> strain_rows; // ε computed row by row (Simulation::strain_rows)
    std::vector<double> w;         // W = S + K of the owned particles, 9 values each
    std::vector<std::uint8_t> state;
    std::vector<double>
        history; // every recorded step's row, one after the other: energies, reactions
    std::vector<double> last_row; // the last step's
    std::int64_t broken = 0;
    std::size_t structured = 0;
    std::size_t regular_at_start = 0, regular_at_end = 0;
    std::size_t scalar_at_end = 0;    // class 1: the scalar kernel (an invalid A⁻¹ after breaks)
    std::size_t surface_at_start = 0; // class 4: masked vector kernels
    std::size_t rows_at_start = 0;    // classes 7 and 8: vector kernels at a row's offset set
    std::size_t lattice_rows = 0;     // rows whose partners the lattice implies (Bonds)
    std::size_t stored_partners = 0;  // partners the explicit rows store
    double dt = 0;                    // from the power iteration on the linearised operator
};

// The 12 x 12 x 12 block, or with `carved` the block cut to a disc's outline (a cylinder along y
// of radius 6.2 d: x-rows of every length from 7 to 12) with a tunnel through it (a cylinder
// along y of radius 1.6 d off the centre: rows interrupted), so that the partners' local offsets
// change from row to row.
ModelData block_or_carved(const ModelConfig& c, int n, int nz, bool carved) {
    if (!carved)
        return test::block(c, {n, n, nz});
    const double d = c.lattice.spacing;
    LatticeSpec s;
    s.type = c.lattice.type;
    s.spacing = d;
    s.box_max = Vec3{(n - 1) * d, (n - 1) * d, (nz - 1) * d};
    Region disc;
    disc.shape = RegionShape::Cylinder;
    disc.axis = 1;
    disc.center = Vec3{5.5 * d, 0, 5.5 * d};
    disc.radius = 6.2 * d;
    s.keep.push_back(disc);
    Region tunnel = disc;
    tunnel.center = Vec3{4.3 * d, 0, 6.6 * d};
    tunnel.radius = 1.6 * d;
    s.holes.push_back(tunnel);
    return build_lattice(s);
}

Outcome run_block(double nu, ShearForm form, bool structured, const std::string& simd = "auto",
                  bool brittle = true, int record_every = 3, bool carved = false) {
    const double e_mod = 36e9, d = 1e-3, us = 1e-7; // u*/d = 1e-4
    auto c = test::elastic_config(e_mod, nu, 2450, d);
    if (brittle)
        c.materials[0].normal.type = LawType::Brittle;
    c.materials[0].normal.u_ult = us;
    c.solver.shear = form;
    c.solver.contacts = true;
    const int n = 12, nz = 12;
    c.boundaries.push_back(test::fixed("bottom", test::face(2, -1, 0.5 * d), {true, true, true}));
    // Pulled (and sheared) fast for 300 steps, then released: bonds break near the ends,
    // the block rebounds and broken bonds come back into contact.
    // (strain rate ~10 /s: failure strain u*/d = 1e-4 after ~10 us, ~80 steps of ~0.13 us)
    BoundaryConfig top =
        test::velocity("top", test::face(2, +1, 0.5 * d), {0.03, 0, 0.1}, {true, false, true});
    top.end = 4e-5;
    top.after = AfterEnd::Free;
    c.boundaries.push_back(top);
    const auto data = block_or_carved(c, n, nz, carved);
    set_structured_kernels(structured);
    set_structured_simd(simd);
    SerialRun run(c, data);
    set_structured_kernels(true);
    const std::size_t regular_at_start = run->structured_particles(2);
    const std::size_t surface_at_start = run->structured_particles(4);
    const std::size_t rows_at_start = run->structured_particles(7) + run->structured_particles(8);
    std::size_t lattice_rows = 0;
    for (std::size_t i = 0; i < run->particles().n_owned; ++i)
        lattice_rows += run->bonds().lattice_row(i);
    // History on every third step (and the last): the recording steps' energies are summed by
    // whichever kernel serves a particle, also on the steps where bonds break (a regular lane
    // with a break is redone by the canonical kernel), so the rows must agree on each of them.
    Outcome o;
    for (int s = 0; s < 800; ++s) {
        const bool record = s % record_every == 0 || s == 799;
        run->step(record);
        if (!record)
            continue;
        o.last_row = run->history_row().values;
        o.history.insert(o.history.end(), o.last_row.begin(), o.last_row.end());
    }
    const auto& p = run->particles();
    o.strain_stored = run->strain_stored();
    if (!o.strain_stored)
        CHECK(p.strain.empty()); // normal springs only: ε is not held
    // Row by row, in two uneven pieces (as a frame's writer asks for them), before
    // update_strain() so that nothing it stores can leak into them.
    run->prepare_strain_rows();
    o.strain_rows.resize(p.n_owned);
    const std::size_t cut = p.n_owned / 3;
    run->strain_rows(0, std::span(o.strain_rows).first(cut));
    run->strain_rows(cut, std::span(o.strain_rows).subspan(cut));
    CHECK_THROWS_AS(run->strain_rows(cut, std::span(o.strain_rows)), Error);
    run->update_strain();
    o.u.assign(p.u.begin(), p.u.begin() + std::ptrdiff_t(p.n_owned));
    o.v = p.v;
    o.strain.assign(p.strain.begin(), p.strain.begin() + std::ptrdiff_t(p.n_owned));
    if (p.uses_shear_w) {
        for (std::size_t i = 0; i < p.n_owned; ++i) {
            const Mat3 w = p.shear_w.get(i);
            o.w.insert(o.w.end(), w.begin(), w.end());
        }
    }
    o.state = run->bonds().state;
    o.broken = run->broken_bonds();
    o.structured = run->structured_particles();
    o.regular_at_start = regular_at_start;
    o.surface_at_start = surface_at_start;
    o.rows_at_start = rows_at_start;
    o.lattice_rows = lattice_rows;
    o.stored_partners = run->bonds().partner.size();
    o.dt = run->dt();
    o.regular_at_end = run->structured_particles(2);
    o.scalar_at_end = run->structured_particles(1);
    set_structured_simd("auto");
    return o;
}

// Largest |a − b| over every component, and (in `scale`) the largest |b|.
template <class Rows> double max_diff(const Rows& a, const Rows& b, double& scale) {
    double diff = 0;
    scale = 0;
    for (std::size_t i = 0; i < a.size(); ++i) {
        for (std::size_t c = 0; c < a[i].size(); ++c) {
            scale = std::max(scale, std::fabs(b[i][c]));
            diff = std::max(diff, std::fabs(a[i][c] - b[i][c]));
        }
    }
    return diff;
}

// The two runs ended in the same state, bit for bit (and, recorded on the same steps, gave the
// same history rows).
void check_same_run(const Outcome& a, const Outcome& b, bool same_records = true) {
    CHECK(a.broken == b.broken);
    CHECK(same_bits(a.state, b.state));
    CHECK(same_bits(a.u, b.u));
    CHECK(same_bits(a.v, b.v));
    CHECK(same_bits(a.strain, b.strain));
    CHECK(same_bits(a.strain_rows, b.strain));
    CHECK(same_bits(a.w, b.w));
    CHECK(same_bits(a.last_row, b.last_row));
    if (same_records)
        CHECK(same_bits(a.history, b.history));
}

} // namespace

TEST_CASE("structured SC-18 kernels give the general loops' bits", "[physics][structured]") {
    struct Case {
        const char* name;
        double nu;
        ShearForm form;
    };
    for (const Case& k : {Case{"energy shear form", 0.2, ShearForm::Energy},
                          Case{"pairwise shear form", 0.2, ShearForm::Pairwise},
                          Case{"normal springs only", 0.25, ShearForm::Energy}}) {
        SECTION(k.name) {
            const Outcome general = run_block(k.nu, k.form, false);
            REQUIRE(general.structured == 0);
            CHECK(general.lattice_rows == 0);
            CHECK(general.stored_partners == general.state.size());
            INFO("broken bonds " << general.broken);
            REQUIRE(general.broken > 0);
            CHECK(general.strain_stored == (k.nu < 0.25));
            CHECK(same_bits(general.strain_rows, general.strain));
            // The energy shear form with k_s > 0 gives regular particles the regular form of
            // τ (structured.cpp): every set must give the scalar regular kernels' bits, and
            // those must agree with the general loops to rounding (the same bonds break).
            const bool regular_form = k.form == ShearForm::Energy && k.nu < 0.25;
            const Outcome reference =
                regular_form ? run_block(k.nu, k.form, true, "none") : general;
            if (regular_form) {
                CHECK(reference.broken == general.broken);
                CHECK(same_bits(reference.state, general.state));
                CHECK(reference.dt == Approx(general.dt).epsilon(1e-12));
                double scale = 0;
                const double diff = max_diff(reference.u, general.u, scale);
                INFO("max |u|: " << scale << " m, max |u - u_general|: " << diff << " m");
                CHECK(scale > 0);
                CHECK(diff < 1e-5 * scale); // (fracture and contacts amplify rounding)
                CHECK_FALSE(same_bits(reference.u, general.u)); // the regular form did run
            }
            std::vector<std::string> sets = structured_simd_available();
            sets.emplace_back("none");
            // x86-64 builds with GCC compile three sets; the default one runs on any CPU.
            CHECK(std::find(sets.begin(), sets.end(), "base") != sets.end());
            for (const std::string& simd : sets) {
                INFO("vector kernels: " << simd);
                const Outcome fast = run_block(k.nu, k.form, true, simd);
                // Every particle's bonds are canonical directions; the interior, 10 x 10 x 10,
                // is regular (vector kernels) at first, and some of it stops being regular as
                // its bonds break; the surface takes the masked vector kernels (class 4) until
                // its bonds break.
                CHECK(fast.structured == 12u * 12u * 12u);
                CHECK(fast.regular_at_start == 1000u);
                CHECK(fast.surface_at_start == 12u * 12u * 12u - 1000u);
                // ... and every particle's partners are at the lattice offsets: no partner,
                // vector or material is stored per bond copy (the same bits nonetheless).
                CHECK(fast.lattice_rows == 12u * 12u * 12u);
                CHECK(fast.stored_partners == 0u);
                CHECK(fast.regular_at_end < fast.regular_at_start);
                // the particles that lost bonds stay vector lanes (masked: their broken bonds
                // left out, or contacts) while their A⁻¹ is valid, as most are
                INFO("regular particles that lost bonds: "
                     << fast.regular_at_start - fast.regular_at_end << ", now scalar "
                     << fast.scalar_at_end);
                CHECK(2 * fast.scalar_at_end < fast.regular_at_start - fast.regular_at_end);
                CHECK(fast.dt == reference.dt);
                check_same_run(fast, reference);
            }
        }
    }
}

TEST_CASE("structured SC-18 kernels on a body whose rows vary give the general loops' bits",
          "[physics][structured]") {
    // A disc's outline with a tunnel (block_or_carved): the partners' offsets change from row to
    // row, so most particles run as vectors at their row's offset set (classes 7 and 8), which
    // must give the bits of the scalar kernels and of the general loops as on the block.
    struct Case {
        const char* name;
        double nu;
        ShearForm form;
    };
    for (const Case& k : {Case{"energy shear form", 0.2, ShearForm::Energy},
                          Case{"pairwise shear form", 0.2, ShearForm::Pairwise},
                          Case{"normal springs only", 0.25, ShearForm::Energy}}) {
        SECTION(k.name) {
            const Outcome general = run_block(k.nu, k.form, false, "auto", true, 3, true);
            REQUIRE(general.structured == 0);
            const std::size_t n = general.u.size();
            INFO("particles " << n << ", broken bonds " << general.broken);
            REQUIRE(n > 1000u);
            REQUIRE(n < 12u * 12u * 12u);
            REQUIRE(general.broken > 0);
            const bool regular_form = k.form == ShearForm::Energy && k.nu < 0.25;
            const Outcome reference =
                regular_form ? run_block(k.nu, k.form, true, "none", true, 3, true) : general;
            if (regular_form) {
                CHECK(reference.broken == general.broken);
                CHECK(same_bits(reference.state, general.state));
                double scale = 0;
                const double diff = max_diff(reference.u, general.u, scale);
                INFO("max |u|: " << scale << " m, max |u - u_general|: " << diff << " m");
                CHECK(scale > 0);
                CHECK(diff < 1e-5 * scale);
            }
            std::vector<std::string> sets = structured_simd_available();
            sets.emplace_back("none");
            for (const std::string& simd : sets) {
                INFO("vector kernels: " << simd);
                const Outcome fast = run_block(k.nu, k.form, true, simd, true, 3, true);
                CHECK(fast.structured == n);
                // the row offset sets serve most of the body (the rest: the first interior
                // row's offsets, classes 2 and 4, and the particles with a partner elsewhere)
                INFO("row classes " << fast.rows_at_start << ", classes 2 and 4 "
                                    << fast.regular_at_start + fast.surface_at_start);
                CHECK(fast.rows_at_start > n / 2);
                check_same_run(fast, reference);
            }
        }
    }
}

TEST_CASE("the regular form of tau agrees with the per-bond sum to rounding",
          "[physics][structured]") {
    // Elastic (nothing breaks, nothing amplifies): the two forms differ only by rounding.
    const Outcome general = run_block(0.2, ShearForm::Energy, false, "auto", false);
    const Outcome regular = run_block(0.2, ShearForm::Energy, true, "auto", false);
    REQUIRE(general.broken == 0);
    CHECK(regular.regular_at_end == 1000u);
    double su = 0, se = 0;
    const double du = max_diff(regular.u, general.u, su);
    const double de = max_diff(regular.strain, general.strain, se);
    INFO("max |u| " << su << ", max |du| " << du << "; max |strain| " << se << ", max |d strain| "
                    << de);
    CHECK(su > 0);
    CHECK(du < 1e-11 * su);
    CHECK(de < 1e-11 * se);
}

TEST_CASE("recording steps do not change the trajectory", "[physics][structured]") {
    // A recording step computes per-bond energies besides the forces; the forces, and so the
    // run, must not depend on how often that happens (in the energy form a regular particle's
    // τ takes the regular form on every step, recording or not).
    for (ShearForm form : {ShearForm::Energy, ShearForm::Pairwise}) {
        const Outcome rare = run_block(0.2, form, true, "auto", true, 97);
        const Outcome every = run_block(0.2, form, true, "auto", true, 1);
        REQUIRE(rare.broken > 0);
        check_same_run(every, rare, false);
    }
}

TEST_CASE("choosing the structured vector kernels", "[physics][structured]") {
    const std::vector<std::string> sets = structured_simd_available();
    REQUIRE_FALSE(sets.empty());
    set_structured_simd(sets.back());
    CHECK(structured_simd() == sets.back());
    set_structured_simd("none");
    CHECK(structured_simd() == "none");
    try {
        set_structured_simd("avx9000");
        FAIL("an unknown set was accepted");
    } catch (const std::invalid_argument& e) {
        const std::string what = e.what();
        CHECK(what.find("\"avx9000\"") != std::string::npos);
        CHECK(what.find("available: auto, none") != std::string::npos);
    }
    CHECK(structured_simd() == "none"); // a refused choice changes nothing
    set_structured_simd("auto");
    CHECK(structured_simd() == sets.front());
}
