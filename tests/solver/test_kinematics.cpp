// Validation 1–3 (issue 2): patch test, rigid motions, homogeneous strain against Hooke's law,
// and the true elastic constants of each lattice. Expected numbers are derived independently of
// the code (closed forms, docs/PHYSICS.md).
#include <catch2/catch.hpp>

#include <cmath>

#include "dlsm/physics/micro_params.hpp"
#include "support.hpp"

using namespace dlsm;
using namespace dlsm::physics;
using dlsm::test::SerialRun;

namespace {

double max_abs(const std::vector<Vec3>& v, std::size_t n) {
    double m = 0;
    for (std::size_t i = 0; i < n; ++i) {
        for (double c : v[i])
            m = std::max(m, std::fabs(c));
    }
    return m;
}

// Hooke stress of an isotropic material for strain e (Voigt, tensor components).
Sym6 hooke(double e_mod, double nu, const Sym6& e) {
    const double lambda = e_mod * nu / ((1 + nu) * (1 - 2 * nu));
    const double mu = e_mod / (2 * (1 + nu));
    const double tr = e[0] + e[1] + e[2];
    Sym6 s;
    for (int k = 0; k < 6; ++k)
        s[k] = 2 * mu * e[k] + (k < 3 ? lambda * tr : 0.0);
    return s;
}

// A general symmetric strain and a small skew part (rotation).
const Sym6 kStrain{1.0e-4, -0.6e-4, 0.35e-4, 0.2e-4, -0.45e-4, 0.3e-4};
const Vec3 kRotation{0.7e-4, -0.25e-4, 0.4e-4}; // rotation vector θ: W x = θ × x

Vec3 linear_field(const Vec3& x) {
    const Vec3 ex = mul(kStrain, x);
    const Vec3 wx{kRotation[1] * x[2] - kRotation[2] * x[1],
                  kRotation[2] * x[0] - kRotation[0] * x[2],
                  kRotation[0] * x[1] - kRotation[1] * x[0]};
    return ex + wx;
}

} // namespace

TEST_CASE("rigid translation and small rigid rotation give zero force", "[physics][rigid]") {
    for (ShearForm form : {ShearForm::Energy, ShearForm::Pairwise}) {
        auto c = test::elastic_config(40e9, 0.2, 2650, 1e-3);
        c.solver.shear = form;
        const auto data = test::block(c, {6, 6, 6});
        SerialRun run(c, data);
        const auto& p = run->particles();
        const std::size_t n = p.n_owned;
        const double kn = run->bonds().params[0].kn;

        std::vector<Vec3> u(n), f;
        for (std::size_t i = 0; i < n; ++i)
            u[i] = {3e-6, -2e-6, 1e-6};
        run->apply_stiffness(u, f);
        CHECK(max_abs(f, n) == 0.0); // Δu = 0 exactly

        const Vec3 theta{1e-6, -2e-6, 1.5e-6};
        double umax = 0;
        for (std::size_t i = 0; i < n; ++i) {
            const Vec3& x = p.x0[i];
            u[i] = {theta[1] * x[2] - theta[2] * x[1], theta[2] * x[0] - theta[0] * x[2],
                    theta[0] * x[1] - theta[1] * x[0]};
            umax = std::max(umax, norm(u[i]));
        }
        run->apply_stiffness(u, f);
        INFO("form " << to_string(form) << ": max |F| = " << max_abs(f, n));
        CHECK(max_abs(f, n) < 1e-12 * kn * umax);
    }
}

namespace {

struct PatchResult {
    double u_error = 0;      // max |u − u_exact| / max |u_exact| over free particles
    double strain_error = 0; // max |ε − ε_exact| / max |ε_exact| over free particles
    std::int64_t steps = 0;
};

// 8³ block; particles within `layers` lattice layers of the surface are given the linear field
// and held; the rest start at rest at u = 0 and relax under local damping.
PatchResult patch_test(ShearForm form, int layers) {
    auto c = test::elastic_config(36e9, 0.2, 2450, 1e-3);
    c.solver.shear = form;
    c.solver.damping = DampingType::Local;
    c.solver.damping_alpha = 0.7;
    const double d = c.lattice.spacing;
    for (int axis = 0; axis < 3; ++axis) {
        for (int side : {-1, 1}) {
            c.boundaries.push_back(test::fixed("b" + std::to_string(axis) + (side < 0 ? "m" : "p"),
                                               test::face(axis, side, (layers - 0.5) * d),
                                               {true, true, true}));
        }
    }
    const auto data = test::block(c, {8, 8, 8});
    SerialRun run(c, data);
    auto& p = run->particles();
    const std::size_t n = p.n_owned;
    const Vec3 centre{3.5 * d, 3.5 * d, 3.5 * d};
    std::vector<char> held(n, 0);
    for (const auto& cb : run->boundaries()) {
        for (auto i : cb.particles)
            held[i] = 1;
    }
    double umax = 0;
    for (std::size_t i = 0; i < n; ++i) {
        const Vec3 exact = linear_field(p.x0[i] - centre);
        umax = std::max(umax, norm(exact));
        p.u[i] = held[i] ? exact : Vec3{};
    }
    PatchResult r;
    for (r.steps = 0; r.steps < 30000; ++r.steps) {
        std::vector<Vec3> before(p.u.begin(), p.u.begin() + std::ptrdiff_t(n));
        run->step();
        double change = 0;
        for (std::size_t i = 0; i < n; ++i)
            change = std::max(change, norm(p.u[i] - before[i]));
        if (change < 1e-15 * umax && r.steps > 100)
            break;
    }
    run->update_strain();
    double emax = 0;
    for (double e : kStrain)
        emax = std::max(emax, std::fabs(e));
    for (std::size_t i = 0; i < n; ++i) {
        if (held[i])
            continue;
        const Vec3 exact = linear_field(p.x0[i] - centre);
        r.u_error = std::max(r.u_error, norm(p.u[i] - exact) / umax);
        for (int k = 0; k < 6; ++k) {
            r.strain_error =
                std::max(r.strain_error, std::fabs(p.strain[i][k] - kStrain[k]) / emax);
        }
    }
    return r;
}

} // namespace

TEST_CASE("patch test: a linear boundary field is reproduced exactly inside", "[physics][patch]") {
    SECTION("pairwise shear form, one held surface layer") {
        const auto r = patch_test(ShearForm::Pairwise, 1);
        INFO("steps " << r.steps << ", u error " << r.u_error << ", strain error "
                      << r.strain_error);
        CHECK(r.u_error < 1e-10);
        CHECK(r.strain_error < 1e-10);
    }
    SECTION("energy shear form, two held surface layers") {
        // The energy form's surface particles (incomplete bond shells) exert a residual shear
        // force on their neighbours; with two held layers every free particle's neighbours have
        // complete shells and the linear field is exact (docs/PHYSICS.md, "Surface effect").
        const auto r = patch_test(ShearForm::Energy, 2);
        INFO("steps " << r.steps << ", u error " << r.u_error << ", strain error "
                      << r.strain_error);
        CHECK(r.u_error < 1e-10);
        CHECK(r.strain_error < 1e-10);
    }
    SECTION("energy shear form, one held layer: the documented surface effect") {
        const auto r = patch_test(ShearForm::Energy, 1);
        INFO("steps " << r.steps << ", u error " << r.u_error << ", strain error "
                      << r.strain_error);
        CHECK(r.u_error >
              1e-8); // the effect exists (so the two-layer result above means something)
        CHECK(r.u_error < 0.02);
        CHECK(r.strain_error < 0.1);
    }
}

TEST_CASE("uniform strain on a periodic block gives the isotropic Hooke stress",
          "[physics][hooke]") {
    const double e_mod = 40e9;
    for (ShearForm form : {ShearForm::Energy, ShearForm::Pairwise}) {
        for (double nu : {-0.5, 0.0, 0.1, 0.2, 0.25, 0.3, 0.35}) {
            auto c = test::elastic_config(e_mod, nu, 2650, 1e-3);
            c.solver.shear = form;
            const std::array<int, 3> n{4, 4, 4};
            const std::array<bool, 3> per{true, true, true};
            test::make_periodic(c, n, per);
            c.domain.macro_strain = kStrain;
            const auto data = test::block(c, n, per);
            SerialRun run(c, data);
            auto& p = run->particles();
            for (std::size_t i = 0; i < p.n_owned; ++i)
                p.u[i] = mul(kStrain, p.x0[i]);
            const double volume = 64 * std::pow(c.lattice.spacing, 3);
            const Sym6 s = run->virial_stress(volume);
            const Sym6 h = hooke(e_mod, nu, kStrain);
            double hmax = 0, err = 0;
            for (int k = 0; k < 6; ++k) {
                hmax = std::max(hmax, std::fabs(h[k]));
                err = std::max(err, std::fabs(s[k] - h[k]));
            }
            INFO("form " << to_string(form) << ", nu " << nu << ": relative error " << err / hmax);
            CHECK(err / hmax < 1e-10); // SC-18 is exactly isotropic (1 % is the bound)
        }
    }
}

namespace {

// Elastic constants C (6×6, Voigt with engineering shear) from the virial stress of six unit
// strains on a periodic block of the lattice.
std::array<std::array<double, 6>, 6> stiffness_matrix(LatticeType lattice, double nu) {
    auto c = test::elastic_config(1.0, nu, 1.0, 1.0, lattice);
    const std::array<int, 3> n{4, 4, 4};
    const std::array<bool, 3> per{true, true, true};
    test::make_periodic(c, n, per);
    const auto data = test::block(c, n, per);
    double volume = 0;
    for (double v : data.particles.volume)
        volume += v;
    std::array<std::array<double, 6>, 6> cm{};
    for (int col = 0; col < 6; ++col) {
        Sym6 e{};
        e[col] = col < 3 ? 1e-4 : 0.5e-4; // engineering shear γ = 1e-4
        c.domain.macro_strain = e;
        SerialRun run(c, data);
        auto& p = run->particles();
        for (std::size_t i = 0; i < p.n_owned; ++i)
            p.u[i] = mul(e, p.x0[i]);
        const Sym6 s = run->virial_stress(volume);
        for (int row = 0; row < 6; ++row)
            cm[row][col] = s[row] / 1e-4;
    }
    return cm;
}

// E and ν along [100] from C11, C12 of a cubic material.
std::pair<double, double> e100(const std::array<std::array<double, 6>, 6>& cm) {
    const double c11 = cm[0][0], c12 = cm[0][1];
    return {(c11 - c12) * (c11 + 2 * c12) / (c11 + c12), c12 / (c11 + c12)};
}

} // namespace

TEST_CASE("true elastic constants of each lattice", "[physics][lattice]") {
    SECTION("SC-18 is exactly isotropic with the input E and nu") {
        for (double nu : {0.0, 0.2, 0.25}) {
            const auto cm = stiffness_matrix(LatticeType::SC18, nu);
            const auto [e, v] = e100(cm);
            CHECK(e == Approx(1.0).epsilon(1e-10));
            CHECK(v == Approx(nu).margin(1e-10));
            const double mu = 1.0 / (2 * (1 + nu));
            CHECK(cm[3][3] == Approx(mu).epsilon(1e-10)); // C44 = μ: isotropic (Zener A = 1)
        }
    }
    SECTION("FCC-12 is cubic, not isotropic: E100 = 0.790 E, nu100 = 0.263 at nu = 0.2") {
        const auto cm = stiffness_matrix(LatticeType::FCC12, 0.2);
        const auto [e, v] = e100(cm);
        CHECK(e == Approx(0.790).margin(0.001));
        CHECK(v == Approx(0.263).margin(0.001));
        const double zener = 2 * cm[3][3] / (cm[0][0] - cm[0][1]);
        CHECK(zener == Approx(1.56).margin(0.01));
    }
}

TEST_CASE("micro-macro stiffness of SC-18 matches the closed form", "[physics][micro]") {
    const double e = 36e9, d = 2e-3;
    for (double nu : {0.0, 0.2, 0.25}) {
        const double alpha = lattice_alpha(LatticeConfig{LatticeType::SC18, d, 0}, 0);
        const auto k = spring_stiffness(e, nu, alpha);
        CHECK(k.kn == Approx(e * d / (5 * (1 - 2 * nu))));
        CHECK(k.ks == Approx(e * d * (1 - 4 * nu) / (5 * (1 + nu) * (1 - 2 * nu))).margin(1e-6));
    }
}

// The least-squares conditioning test (kLsqMinEigenRatio, docs/PHYSICS.md "One step") reads the
// smallest eigenvalue of A: exact on known spectra, rotated and repeated.
TEST_CASE("min_eigenvalue of symmetric 3x3 matrices", "[kinematics][lsq]") {
    using dlsm::physics::min_eigenvalue;
    using dlsm::physics::Sym6;
    CHECK(min_eigenvalue(Sym6{2, 2, 2, 0, 0, 0}) == 2.0);
    CHECK(min_eigenvalue(Sym6{3, 1, 2, 0, 0, 0}) == 1.0);
    // [[2,.5,.5],[.5,2,.5],[.5,.5,2]] (a SC-18 corner particle's A in units of a²): 3, 1.5, 1.5
    CHECK(min_eigenvalue(Sym6{2, 2, 2, 0.5, 0.5, 0.5}) == Approx(1.5).epsilon(1e-14));
    // diag(5, 1, 1e-3) rotated by 30° about z and 40° about x: the same spectrum
    const double c = std::cos(0.5235987755982988), s = std::sin(0.5235987755982988);
    const double cx = std::cos(0.6981317007977318), sx = std::sin(0.6981317007977318);
    const double rz[3][3] = {{c, -s, 0}, {s, c, 0}, {0, 0, 1}};
    const double rx[3][3] = {{1, 0, 0}, {0, cx, -sx}, {0, sx, cx}};
    double r[3][3]{};
    for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j)
            for (int k = 0; k < 3; ++k)
                r[i][j] += rx[i][k] * rz[k][j];
    const double lambda[3] = {5, 1, 1e-3};
    double m[3][3]{};
    for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j)
            for (int k = 0; k < 3; ++k)
                m[i][j] += r[i][k] * lambda[k] * r[j][k];
    const Sym6 a{m[0][0], m[1][1], m[2][2], m[1][2], m[0][2], m[0][1]};
    CHECK(min_eigenvalue(a) == Approx(1e-3).margin(1e-13));
    // Below the conditioning bound: λ_min / (tr/3) = 1e-3 / 2.0003 < 0.05.
    CHECK(min_eigenvalue(a) < dlsm::physics::kLsqMinEigenRatio * dlsm::physics::trace(a) / 3.0);
}
