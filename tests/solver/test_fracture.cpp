// Validation 7–8 (issue 2): damage laws (seed eqs. 7–11), irreversibility, compression never
// breaks a bond, brittle tensile strength ≈ E u*/d, broken bonds as contacts, new contacts, and
// the boundary conditions the fracture examples use.
#include <catch2/catch.hpp>

#include <cmath>

#include "dlsm/physics/damage_law.hpp"
#include "support.hpp"

using namespace dlsm;
using namespace dlsm::physics;
using dlsm::test::SerialRun;

namespace {

// Seed eq. 10 (force form, printed correctly in the paper) for k0 = 1, u* = 1, written here
// independently of the solver's evaluator.
double eq10_force(double u, double d1, double d2, double kred) {
    if (u <= d1)
        return u;
    if (u <= d2)
        return d1 + (kred * d2 - d1) * (u - d1) / (d2 - d1);
    if (u <= 1)
        return kred * d2 * (1 - u) / (1 - d2);
    return 0;
}

DamageLaw law(LawType t, double u_ult, double d1 = 1, double d2 = 1, double k = 0, double b = 0.3) {
    DamageLaw l;
    l.type = t;
    l.u_ult = u_ult;
    l.delta1 = d1;
    l.delta2 = d2;
    l.k_red = k;
    l.beta = b;
    return l;
}

// Two particles d apart along x with one bond (no shear: a single bond gives no strain).
struct Pair {
    ModelConfig c;
    ModelData data;
    Pair(const DamageLaw& normal, bool contacts = true) {
        c = test::elastic_config(1e9, 0.2, 1000, 1e-3);
        c.materials[0].normal = normal;
        c.solver.contacts = contacts;
        LatticeSpec s;
        s.spacing = 1e-3;
        s.box_min = {0, 0, 0};
        s.box_max = {1e-3, 0, 0};
        data = build_lattice(s);
    }
};

// Force on particle 0 from the bond when particle 1 is displaced by `stretch` along x.
double bond_force(SerialRun& run, double stretch) {
    auto& p = run->particles();
    p.u[0] = {0, 0, 0};
    p.u[1] = {stretch, 0, 0};
    p.v[0] = p.v[1] = Vec3{};
    run->step();
    return p.f[0][0]; // F on particle 0 (toward 1 in tension)
}

} // namespace

TEST_CASE("each damage law reproduces its force-deformation curve", "[physics][damage]") {
    const double u = 1.0; // u* = 1: α = u
    struct Case {
        LawType type;
        double d1, d2, k;
    };
    for (Case cs :
         {Case{LawType::Brittle, 1, 1, 0}, Case{LawType::Bilinear, 0.6, 1, 0},
          Case{LawType::Trilinear, 0.4, 0.7, 0.8}, Case{LawType::Trilinear, 0.5, 0.8, 0.3}}) {
        const DamageEvaluator ev(law(cs.type, u, cs.d1, cs.d2, cs.k));
        for (int k = 1; k <= 99; ++k) {
            const double a = k / 100.0;
            const double f = (1 - ev.damage(a)) * a; // eq. 8 with k0 = 1
            INFO(to_string(cs.type) << " at alpha " << a);
            CHECK(f == Approx(eq10_force(a, cs.d1, cs.d2, cs.k)).margin(1e-12));
        }
        CHECK(ev.damage(1.0) == 1.0);
        CHECK(ev.damage(1.5) == 1.0);
        CHECK(ev.damage(-0.5) == 0.0); // compression: no damage
    }
    // Nonlinear law (eq. 11 as reconstructed): continuous at δ1 and δ2, f̃(δ2) = (1−β)δ1 + βKδ2.
    const double d1 = 0.3, d2 = 0.6, k = 0.9, b = 0.3;
    const DamageEvaluator nl(law(LawType::Nonlinear, 1.0, d1, d2, k, b));
    auto f = [&](double a) { return (1 - nl.damage(a)) * a; };
    CHECK(f(d1 - 1e-9) == Approx(f(d1 + 1e-9)).margin(1e-7));
    CHECK(f(d2 - 1e-9) == Approx(f(d2 + 1e-9)).margin(1e-7));
    CHECK(f(d2) == Approx((1 - b) * d1 + b * k * d2).margin(1e-12));
    const double dmid = 0.5; // d = (α − δ1)/(δ2 − δ1) = 0.5
    CHECK(f(d1 + dmid * (d2 - d1)) == Approx(d1 + b * (k * d2 - d1) * dmid * std::exp(1 - dmid)));
}

TEST_CASE("bond damage follows the law, never decreases and unloads secant-wise",
          "[physics][damage]") {
    const double us = 1e-6;
    Pair pair(law(LawType::Trilinear, us, 0.4, 0.7, 0.8));
    SerialRun run(pair.c, pair.data);
    const double kn = run->bonds().params[0].kn;
    const DamageEvaluator ev(pair.c.materials[0].normal);
    // Load to α = 0.6, then unload to 0.3 and reload: the unloading force is secant.
    for (double a : {0.2, 0.4, 0.5, 0.6}) {
        const double fa = bond_force(run, a * us);
        CHECK(fa == Approx(kn * us * eq10_force(a, 0.4, 0.7, 0.8)).epsilon(1e-9));
    }
    const double d_peak = run->bonds().damage_n[0];
    CHECK(d_peak > 0);
    const double f_un = bond_force(run, 0.3 * us);
    CHECK(run->bonds().damage_n[0] == d_peak); // unloading keeps the damage
    CHECK(f_un == Approx((1 - d_peak) * kn * 0.3 * us).epsilon(1e-9));
    CHECK(f_un < kn * 0.3 * us); // below the virgin curve
    // Both copies of the bond hold the same damage.
    CHECK(run->bonds().damage_n[0] == run->bonds().damage_n[1]);
    // Beyond u*: broken; then only compression acts (contact).
    bond_force(run, 1.01 * us);
    CHECK(run->broken_bonds() == 1);
    CHECK(bond_force(run, 0.5 * us) == 0.0);
    const double fc = bond_force(run, -0.5 * us);
    CHECK(fc == Approx(-kn * 0.5 * us).epsilon(1e-12)); // pushes particle 0 away
    CHECK(run->broken_bonds() == 1);
}

TEST_CASE("compression never breaks a bond", "[physics][damage]") {
    const double us = 1e-6;
    Pair pair(law(LawType::Brittle, us));
    SerialRun run(pair.c, pair.data);
    const double kn = run->bonds().params[0].kn;
    for (double a : {-0.5, -1.0, -5.0, -50.0}) {
        const double fc = bond_force(run, a * us);
        CHECK(fc == Approx(kn * a * us).epsilon(1e-12));
        CHECK(run->bonds().state[0] == kIntact);
        // Brittle: an intact bond has D = 0, which is not stored (no law softens).
        CHECK(run->bonds().damage_n.empty());
    }
    CHECK(run->broken_bonds() == 0);
    bond_force(run, 0.999 * us);
    CHECK(run->broken_bonds() == 0);
    bond_force(run, 1.0 * us);
    CHECK(run->broken_bonds() == 1);
}

TEST_CASE("brittle tension: first failure at u*, peak stress 0.85-1.02 E u*/d",
          "[physics][tension]") {
    const double e_mod = 36e9, nu = 0.2, d = 1e-3, us = 1e-7; // σ_t ≈ E u*/d = 3.6 MPa
    auto c = test::elastic_config(e_mod, nu, 2450, d);
    c.materials[0].normal = law(LawType::Brittle, us);
    c.solver.damping = DampingType::Local;
    c.solver.damping_alpha = 0.7;
    const int n = 8, nz = 16;
    const double height = (nz - 1) * d;
    c.boundaries.push_back(test::fixed("bottom", test::face(2, -1, 0.5 * d), {false, false, true}));
    // Strain rate chosen so that failure (strain u*/d = 1e-4) takes ~120 transit times.
    const double rate = 1e-4 / (120 * height / 4000.0);
    BoundaryConfig top = test::velocity("top", test::face(2, +1, 0.5 * d), {0, 0, rate * height},
                                        {false, false, true});
    top.area = n * n * d * d;
    top.gauge_length = height;
    c.boundaries.push_back(top);
    const auto data = test::block(c, {n, n, nz});
    SerialRun run(c, data);
    const auto& p = run->particles();
    const auto& b = run->bonds();

    double peak = 0;
    bool first_checked = false;
    for (int s = 0; s < 200000; ++s) {
        // Largest normal deformation over intact bonds before the step (what the step sees).
        double max_un = 0;
        int above = 0;
        for (std::size_t i = 0; i < p.n_owned; ++i) {
            Bonds::RowScratch scratch;
            const Bonds::Row r = b.row(i, scratch);
            for (std::uint32_t k = b.offset[i]; k < b.offset[i + 1]; ++k) {
                if (b.state[k] != kIntact)
                    continue;
                const std::uint32_t slot = k - b.offset[i];
                const Vec3 dd = b.d.table[r.dir[slot]].d;
                const double un =
                    dot(p.u[std::size_t(r.partner[slot])] - p.u[i], (1.0 / norm(dd)) * dd);
                max_un = std::max(max_un, un);
                if (un >= us)
                    ++above;
            }
        }
        const auto broken_before = run->broken_bonds();
        run->step(true);
        const auto row = run->history_row();
        peak = std::max(peak, row.values[16]); // top_stress: 4 globals, 6 bottom, 6 top, stress
        const auto broken_after = run->broken_bonds();
        if (!first_checked && broken_after > broken_before) {
            // The first bonds break exactly in the step whose deformation reaches u*.
            CHECK(max_un >= us);
            CHECK(max_un < 1.01 * us);
            CHECK(broken_after == above / 2); // each bond counted from both ends
            first_checked = true;
        }
        if (first_checked && broken_after > 50 && row.values[16] < 0.3 * peak)
            break;
    }
    REQUIRE(first_checked);
    const double ratio = peak / (e_mod * us / d);
    INFO("peak stress / (E u*/d) = " << ratio);
    CHECK(ratio > 0.85);
    CHECK(ratio < 1.02);
}

TEST_CASE("history columns name what they hold", "[physics][history]") {
    auto c = test::elastic_config(1e9, 0.2, 1000, 1e-3);
    c.boundaries.push_back(test::fixed("bottom", test::face(2, -1, 0.5e-3), {false, false, true}));
    BoundaryConfig top = test::velocity("top", test::face(2, +1, 0.5e-3), {0, 0, 1e-3});
    top.area = 1e-6;
    top.gauge_length = 1e-3;
    c.boundaries.push_back(top);
    c.output.probes.push_back({"mid", {1e-3, 1e-3, 1e-3}});
    const auto data = test::block(c, {3, 3, 3});
    SerialRun run(c, data);
    const auto cols = run->history_columns();
    REQUIRE(cols.size() == 4 + 6 + 8 + 6);
    CHECK(cols[4] == "bottom_fx");
    CHECK(cols[15] == "top_uz");
    CHECK(cols[16] == "top_stress");
    CHECK(cols[17] == "top_strain");
    CHECK(cols[21] == "mid_vx");
    for (int s = 0; s < 20; ++s)
        run->step(s == 19);
    const auto row = run->history_row();
    REQUIRE(row.values.size() == cols.size());
    CHECK(row.step == 19);
    // The top platen moves at 1 mm/s: at t_19 it has moved 19 steps of v Δt.
    CHECK(row.values[15] == Approx(1e-3 * 19 * run->dt()).epsilon(1e-9)); // top_uz
    CHECK(row.values[17] == Approx(row.values[15] / 1e-3));               // top_strain
}

TEST_CASE("pressure boundary applies P A per particle; velocity boundaries end as told",
          "[physics][boundary]") {
    auto c = test::elastic_config(1e9, 0.2, 1000, 1e-3);
    BoundaryConfig pr;
    pr.name = "blast";
    pr.type = BoundaryType::Pressure;
    pr.region = test::face(0, -1, 0.5e-3);
    pr.normal = {-1, 0, 0};
    pr.pressure.t = {0, 1.0};
    pr.pressure.value = {2e6, 2e6};
    c.boundaries.push_back(pr);
    BoundaryConfig v =
        test::velocity("push", test::face(0, +1, 0.5e-3), {-0.1, 0, 0}, {true, false, false});
    v.after = AfterEnd::Hold;
    const auto data = test::block(c, {4, 4, 4});
    {
        SerialRun run(c, data);
        run->step(true);
        const auto row = run->history_row();
        // Applied force of the pressure boundary: 16 particles × 2 MPa × (1 mm)² along +x.
        CHECK(row.values[4] == Approx(16 * 2e6 * 1e-6).epsilon(1e-12));
        CHECK(row.values[5] == 0.0);
    }
    c.boundaries = {};
    for (AfterEnd after : {AfterEnd::Hold, AfterEnd::Free}) {
        v.after = after;
        c.boundaries = {v};
        SerialRun run(c, data);
        const double end = 5.5 * run->dt();
        c.boundaries[0].end = end;
        SerialRun run2(c, data);
        for (int s = 0; s < 10; ++s)
            run2->step();
        const auto& p = run2->particles();
        const auto i = run2->boundaries()[0].particles[0];
        if (after == AfterEnd::Hold) {
            CHECK(p.v[i][0] == 0.0);
            CHECK(p.u[i][0] ==
                  Approx(-0.1 * 5 * run2->dt()).epsilon(1e-12)); // (s + ½)Δt < end: 5 steps
        } else {
            CHECK(p.v[i][0] != 0.0); // released: moves with the body
        }
    }
}

TEST_CASE("contacts between never-bonded particles repel and conserve momentum",
          "[physics][contact]") {
    // Two 2×2×2 blocks, not bonded to each other, approaching along x.
    auto c = test::elastic_config(1e9, 0.2, 1000, 1e-3);
    LatticeSpec s;
    s.spacing = 1e-3;
    s.box_min = {0, 0, 0};
    s.box_max = {1e-3, 1e-3, 1e-3};
    ModelData a = build_lattice(s);
    s.box_min = {2.2e-3, 0, 0};
    s.box_max = {3.2e-3, 1e-3, 1e-3};
    ModelData b = build_lattice(s);
    ModelData data = a;
    const auto off = static_cast<std::int64_t>(a.particles.size());
    for (std::size_t i = 0; i < b.particles.size(); ++i) {
        data.particles.id.push_back(b.particles.id[i] + off);
        data.particles.position.push_back(b.particles.position[i]);
        data.particles.volume.push_back(b.particles.volume[i]);
        data.particles.radius.push_back(b.particles.radius[i]);
        data.particles.material.push_back(0);
    }
    for (std::size_t k = 0; k < b.bonds.size(); ++k) {
        data.bonds.pairs.push_back({b.bonds.pairs[k][0] + off, b.bonds.pairs[k][1] + off});
        data.bonds.material.push_back(0);
    }
    InitialCondition left, right;
    left.region.shape = right.region.shape = RegionShape::Box;
    left.region.min = {-1, -1, -1};
    left.region.max = {1.5e-3, 1, 1};
    left.velocity = {1.0, 0, 0};
    right.region.min = {1.5e-3, -1, -1};
    right.region.max = {1, 1, 1};
    right.velocity = {-1.0, 0, 0};
    c.initial = {left, right};
    for (bool enabled : {true, false}) {
        c.solver.new_contacts = enabled;
        SerialRun run(c, data);
        const auto& p = run->particles();
        // The gap (0.2 mm beyond contact) closes in 0.1 ms at 2 m/s; run 1 ms.
        const auto steps = std::int64_t(1e-3 / run->dt());
        for (std::int64_t k = 0; k < steps; ++k)
            run->step();
        Vec3 momentum{};
        double left_vx = 0;
        for (std::size_t i = 0; i < p.n_owned; ++i) {
            momentum += p.mass[i] * p.v[i];
            if (p.gid[i] < off)
                left_vx += p.v[i][0] / double(off);
        }
        INFO("contacts " << enabled << ": mean vx of the left block " << left_vx);
        CHECK(std::fabs(momentum[0]) < 1e-12 * p.mass[0]);
        if (enabled) {
            CHECK(left_vx < 0); // bounced back
        } else {
            CHECK(left_vx == Approx(1.0)); // passed through each other
        }
    }
}
