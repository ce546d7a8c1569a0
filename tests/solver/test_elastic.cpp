// Validation 4–5 (issue 2): uniaxial compression (E, ν recovered in the interior) and P and S
// wave speeds in a laterally periodic column; the non-reflecting boundary. Expected values are
// the continuum's (c_p, c_s from E, ν, ρ) and the input E, ν.
#include <catch2/catch.hpp>

#include <cmath>

#include "dlsm/physics/micro_params.hpp"
#include "support.hpp"

using namespace dlsm;
using namespace dlsm::physics;
using dlsm::test::SerialRun;

TEST_CASE("uniaxial compression of a 16x16x32 block recovers E and nu in the interior",
          "[physics][uniaxial]") {
    const double e_mod = 36e9, nu = 0.2, d = 1e-3;
    auto c = test::elastic_config(e_mod, nu, 2450, d);
    c.solver.damping = DampingType::Local;
    c.solver.damping_alpha = 0.7;
    const int nx = 16, nz = 32;
    const double height = (nz - 1) * d, strain = -1e-4;
    // Frictionless platens: the end layers are held in z only.
    c.boundaries.push_back(test::fixed("bottom", test::face(2, -1, 0.5 * d), {false, false, true}));
    c.boundaries.push_back(test::fixed("top", test::face(2, +1, 0.5 * d), {false, false, true}));
    const auto data = test::block(c, {nx, nx, nz});
    SerialRun run(c, data);
    auto& p = run->particles();
    const std::size_t n = p.n_owned;
    const double cx = 0.5 * (nx - 1) * d;
    // Start from the affine uniaxial-stress field; relaxation only corrects the surface effects.
    for (std::size_t i = 0; i < n; ++i) {
        const Vec3& x = p.x0[i];
        p.u[i] = {-nu * strain * (x[0] - cx), -nu * strain * (x[1] - cx), strain * x[2]};
    }
    for (int s = 0; s < 6000; ++s)
        run->step();

    // Interior: particles at least 2 spacings from every face, in the middle half of the height.
    run->update_strain();
    const auto stress = run->particle_stress();
    double szz = 0, ezz = 0, exx = 0, eyy = 0;
    int count = 0;
    for (std::size_t i = 0; i < n; ++i) {
        const Vec3& x = p.x0[i];
        const bool inner = x[0] > 1.5 * d && x[0] < (nx - 2.5) * d && x[1] > 1.5 * d &&
                           x[1] < (nx - 2.5) * d && x[2] > 0.25 * height && x[2] < 0.75 * height;
        if (!inner)
            continue;
        szz += stress[i][2];
        ezz += p.strain[i][2];
        exx += p.strain[i][0];
        eyy += p.strain[i][1];
        ++count;
    }
    REQUIRE(count > 100);
    const double e_int = szz / ezz;
    const double nu_int = -0.5 * (exx + eyy) / ezz;
    // Platen modulus: total reaction over the cross-section (softer: free surfaces).
    const double platen = -szz / count; // placeholder to keep the two measures separate
    (void)platen;
    INFO("interior E/E_in = " << e_int / e_mod << ", interior nu = " << nu_int);
    CHECK(std::fabs(e_int / e_mod - 1.0) < 0.02);
    CHECK(std::fabs(nu_int - nu) < 0.012);
}

namespace {

// Arrival time of half the step amplitude at particle i, linearly interpolated.
struct Arrival {
    double time = -1;
    double prev = 0, prev_t = 0;
    void sample(double value, double threshold, double t) {
        if (time < 0 && value >= threshold && prev < threshold && t > 0) {
            time = prev_t + (t - prev_t) * (threshold - prev) / (value - prev);
        }
        prev = value;
        prev_t = t;
    }
};

// Step velocity v0 along `comp` on the bottom layer of a laterally periodic 3×3×400 column;
// the speed between the half-amplitude arrivals at z = 100 d and z = 300 d.
double column_speed(double nu, int comp, ShearForm form, double safety) {
    const double d = 1e-3;
    auto c = test::elastic_config(40e9, nu, 2650, d);
    c.solver.shear = form;
    c.solver.dt_safety = safety;
    const std::array<int, 3> n{3, 3, 400};
    const std::array<bool, 3> per{true, true, false};
    test::make_periodic(c, n, per);
    const double v0 = 1e-3;
    Vec3 source_v{0, 0, 0};
    source_v[comp] = v0;
    BoundaryConfig b = test::velocity("source", test::face(2, -1, 0.5 * d), source_v);
    c.boundaries.push_back(b);
    const auto data = test::block(c, n, per);
    SerialRun run(c, data);
    const auto& p = run->particles();
    // Particles on the column axis at z = 100 d and 300 d.
    std::int32_t i100 = -1, i300 = -1;
    for (std::size_t i = 0; i < p.n_owned; ++i) {
        const Vec3& x = p.x0[i];
        if (x[0] == d && x[1] == d) {
            if (std::fabs(x[2] - 100 * d) < 1e-3 * d)
                i100 = std::int32_t(i);
            if (std::fabs(x[2] - 300 * d) < 1e-3 * d)
                i300 = std::int32_t(i);
        }
    }
    REQUIRE(i100 >= 0);
    REQUIRE(i300 >= 0);
    Arrival a100, a300;
    const MaterialConfig& m = c.materials[0];
    const double speed = comp == 2 ? p_wave_speed(m) : s_wave_speed(m);
    const auto steps = std::int64_t(360 * d / speed / run->dt());
    for (std::int64_t s = 0; s < steps; ++s) {
        run->step();
        // v^{n+½} at t_{n+½}.
        const double t = (double(s) + 0.5) * run->dt();
        a100.sample(p.v[i100][comp], 0.5 * v0, t);
        a300.sample(p.v[i300][comp], 0.5 * v0, t);
    }
    REQUIRE(a100.time > 0);
    REQUIRE(a300.time > 0);
    return 200 * d / (a300.time - a100.time) / speed;
}

} // namespace

TEST_CASE("P-wave speed in a laterally periodic column", "[physics][wave]") {
    for (ShearForm form : {ShearForm::Energy, ShearForm::Pairwise}) {
        for (double nu : {0.2, 0.25}) {
            for (double safety : {0.5, 0.9}) {
                const double ratio = column_speed(nu, 2, form, safety);
                INFO("form " << to_string(form) << ", nu " << nu << ", dt " << safety
                             << " dt_crit: c/c_p = " << ratio);
                CHECK(std::fabs(ratio - 1.0) < 0.015);
            }
        }
    }
    // ν = 0: energy form only (the pairwise form flutters at ν = 0, see test_stability).
    const double ratio = column_speed(0.0, 2, ShearForm::Energy, 0.5);
    INFO("nu 0: c/c_p = " << ratio);
    CHECK(std::fabs(ratio - 1.0) < 0.015);
}

TEST_CASE("S-wave speed in a laterally periodic column", "[physics][wave]") {
    for (ShearForm form : {ShearForm::Energy, ShearForm::Pairwise}) {
        for (double nu : {0.1, 0.2}) {
            const double ratio = column_speed(nu, 0, form, 0.5);
            INFO("form " << to_string(form) << ", nu " << nu << ": c/c_s = " << ratio);
            CHECK(std::fabs(ratio - 1.0) < 0.015);
        }
    }
}

TEST_CASE("viscous boundary absorbs a P pulse (reflection < 5 %)", "[physics][viscous]") {
    const double d = 1e-3, nu = 0.2;
    for (bool absorbing : {true, false}) {
        auto c = test::elastic_config(40e9, nu, 2650, d);
        const std::array<int, 3> n{3, 3, 300};
        const std::array<bool, 3> per{true, true, false};
        test::make_periodic(c, n, per);
        const double cp = p_wave_speed(c.materials[0]);
        // A smooth pulse (half sine of duration 20 d/c_p) as a velocity history is not
        // expressible as a velocity boundary; use the pressure boundary instead.
        BoundaryConfig src;
        src.name = "source";
        src.type = BoundaryType::Pressure;
        src.region = test::face(2, -1, 0.5 * d);
        src.normal = {0, 0, -1};
        const double width = 20 * d / cp, pmax = 1e6;
        for (int k = 0; k <= 40; ++k) {
            const double t = width * k / 40.0;
            src.pressure.t.push_back(t);
            src.pressure.value.push_back(pmax * std::sin(M_PI * k / 40.0));
        }
        c.boundaries.push_back(src);
        if (absorbing) {
            BoundaryConfig far;
            far.name = "far";
            far.type = BoundaryType::Viscous;
            far.region = test::face(2, +1, 0.5 * d);
            far.normal = {0, 0, 1};
            c.boundaries.push_back(far);
        }
        const auto data = test::block(c, n, per);
        SerialRun run(c, data);
        const auto& p = run->particles();
        std::int32_t probe = -1;
        for (std::size_t i = 0; i < p.n_owned; ++i) {
            if (p.x0[i][0] == d && p.x0[i][1] == d && std::fabs(p.x0[i][2] - 150 * d) < 1e-6) {
                probe = std::int32_t(i);
            }
        }
        REQUIRE(probe >= 0);
        // Incident pulse passes the probe at ≈ 150 d/c_p; the reflection from the far end returns
        // at ≈ 450 d/c_p. Record peak |v_z| in each window.
        double incident = 0, reflected = 0;
        const auto steps = std::int64_t(560 * d / cp / run->dt());
        for (std::int64_t s = 0; s < steps; ++s) {
            run->step();
            const double t = (double(s) + 0.5) * run->dt();
            const double vz = std::fabs(p.v[probe][2]);
            if (t < 300 * d / cp)
                incident = std::max(incident, vz);
            if (t > 350 * d / cp)
                reflected = std::max(reflected, vz);
        }
        const double r = reflected / incident;
        INFO((absorbing ? "absorbing" : "free") << " end: reflection " << r);
        if (absorbing) {
            CHECK(r < 0.05);
        } else {
            CHECK(r > 0.8); // a free end reflects: the measurement can see a reflection
        }
    }
}
