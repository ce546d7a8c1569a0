// Validation 6 (issue 2) and the supported range of Poisson's ratio: energy conservation, the
// stable time step (Bloch analysis with the real force routine, refusal above the limit), and
// perturbed dynamic runs that show which configurations grow without bound.
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <random>

#include "dlsm/base/error.hpp"
#include "dlsm/physics/micro_params.hpp"
#include "support.hpp"

using namespace dlsm;
using namespace dlsm::physics;
using dlsm::test::SerialRun;

namespace {

// Eigenvalues of a real symmetric n×n matrix (cyclic Jacobi).
std::vector<double> symmetric_eigenvalues(std::vector<std::vector<double>> a) {
    const std::size_t n = a.size();
    for (int sweep = 0; sweep < 100; ++sweep) {
        double off = 0;
        for (std::size_t p = 0; p < n; ++p)
            for (std::size_t q = p + 1; q < n; ++q)
                off += a[p][q] * a[p][q];
        if (off < 1e-30)
            break;
        for (std::size_t p = 0; p < n; ++p) {
            for (std::size_t q = p + 1; q < n; ++q) {
                if (std::fabs(a[p][q]) < 1e-300)
                    continue;
                const double theta = 0.5 * (a[q][q] - a[p][p]) / a[p][q];
                const double t =
                    (theta >= 0 ? 1.0 : -1.0) / (std::fabs(theta) + std::sqrt(theta * theta + 1.0));
                const double c = 1.0 / std::sqrt(t * t + 1.0), s = t * c;
                for (std::size_t k = 0; k < n; ++k) {
                    const double akp = a[k][p], akq = a[k][q];
                    a[k][p] = c * akp - s * akq;
                    a[k][q] = s * akp + c * akq;
                }
                for (std::size_t k = 0; k < n; ++k) {
                    const double apk = a[p][k], aqk = a[q][k];
                    a[p][k] = c * apk - s * aqk;
                    a[q][k] = s * apk + c * aqk;
                }
            }
        }
    }
    std::vector<double> ev(n);
    for (std::size_t k = 0; k < n; ++k)
        ev[k] = a[k][k];
    std::sort(ev.begin(), ev.end());
    return ev;
}

// Total energy of a free run from a given initial state; returns max |E/E0 − 1| or the ratio
// E_end/E0 (growth) over `steps`.
struct EnergyTrace {
    double max_drift = 0;
    double final_ratio = 1;
};

EnergyTrace run_energy(SerialRun& run, std::int64_t steps, std::int64_t every) {
    EnergyTrace tr;
    double e0 = 0;
    for (std::int64_t s = 0; s < steps; ++s) {
        const bool rec = s % every == 0 || s + 1 == steps;
        run->step(rec);
        if (!rec)
            continue;
        const double e = run->history_row().values[2];
        if (s == 0)
            e0 = e;
        if (!std::isfinite(e)) {
            tr.final_ratio = std::numeric_limits<double>::infinity();
            tr.max_drift = tr.final_ratio;
            return tr;
        }
        tr.max_drift = std::max(tr.max_drift, std::fabs(e / e0 - 1.0));
        tr.final_ratio = e / e0;
    }
    return tr;
}

void perturb(Particles& p, double amplitude, std::uint64_t seed) {
    std::mt19937_64 rng(seed);
    std::normal_distribution<double> g(0, 1);
    for (std::size_t i = 0; i < p.n_owned; ++i) {
        p.u[i] = {amplitude * g(rng), amplitude * g(rng), amplitude * g(rng)};
    }
}

// Removes every bond whose (deterministic) hash falls below `fraction`: a damaged lattice.
void remove_bonds(ModelData& data, double fraction, std::uint64_t seed) {
    std::mt19937_64 rng(seed);
    std::uniform_real_distribution<double> u(0, 1);
    BondSet kept;
    for (std::size_t k = 0; k < data.bonds.size(); ++k) {
        if (u(rng) < fraction)
            continue;
        kept.pairs.push_back(data.bonds.pairs[k]);
        kept.material.push_back(data.bonds.material[k]);
    }
    data.bonds = kept;
}

// Removes each particle with probability `fraction` (and its bonds): a block with holes, its
// outline irregular inside and out.
void remove_particles(ModelData& data, double fraction, std::uint64_t seed) {
    std::mt19937_64 rng(seed);
    std::uniform_real_distribution<double> u(0, 1);
    ParticleSet kept;
    std::vector<std::int64_t> gone;
    const ParticleSet& p = data.particles;
    for (std::size_t i = 0; i < p.size(); ++i) {
        if (u(rng) < fraction) {
            gone.push_back(p.id[i]);
            continue;
        }
        kept.id.push_back(p.id[i]);
        kept.position.push_back(p.position[i]);
        kept.volume.push_back(p.volume[i]);
        kept.radius.push_back(p.radius[i]);
        kept.material.push_back(p.material[i]);
    }
    std::sort(gone.begin(), gone.end());
    const auto removed = [&](std::int64_t id) {
        return std::binary_search(gone.begin(), gone.end(), id);
    };
    BondSet bonds;
    for (std::size_t k = 0; k < data.bonds.size(); ++k) {
        const auto& pair = data.bonds.pairs[k];
        if (removed(pair[0]) || removed(pair[1]))
            continue;
        bonds.pairs.push_back(pair);
        bonds.material.push_back(data.bonds.material[k]);
    }
    data.particles = std::move(kept);
    data.bonds = std::move(bonds);
}

// An elastic block of n³ sites with 10 % of its particles removed at random, perturbed at rest
// (1e-6 m), no damping: the energy at the end over the energy at the start, and the first
// divergence() the run reports on its rows (recorded every `every` steps).
struct HoledRun {
    double ratio = 1;
    std::string divergence;
    std::int64_t steps_run = 0;
};

HoledRun holed_run(double nu, int n, std::uint64_t seed, std::int64_t steps, std::int64_t every) {
    auto c = test::elastic_config(1.0, nu, 1.0, 1.0);
    auto data = test::block(c, {n, n, n});
    remove_particles(data, 0.1, seed);
    SerialRun run(c, data);
    perturb(run->particles(), 1e-6, seed + 1);
    HoledRun out;
    double e0 = 0;
    for (std::int64_t s = 0; s < steps; ++s) {
        const bool rec = s % every == 0 || s + 1 == steps;
        run->step(rec);
        out.steps_run = s + 1;
        if (!rec)
            continue;
        const auto row = run->history_row();
        if (s == 0)
            e0 = row.values[2];
        out.ratio = row.values[2] / e0;
        out.divergence = run->divergence(row);
        if (!out.divergence.empty())
            break;
    }
    return out;
}

ModelConfig unit_config(double nu, ShearForm form) {
    auto c = test::elastic_config(1.0, nu, 1.0, 1.0);
    c.solver.shear = form;
    return c;
}

} // namespace

TEST_CASE("no damping, no failure: energy drift below 0.1 % over 10,000 steps",
          "[physics][energy]") {
    // The default (energy) form is conservative; leapfrog then conserves ½ v⁻·M v⁺ + ½ uᵀK u
    // to round-off. (The pairwise form drifts by several per cent: docs/PHYSICS.md.)
    for (ShearForm form : {ShearForm::Energy}) {
        auto c = test::elastic_config(36e9, 0.2, 2450, 1e-3);
        c.solver.shear = form;
        const auto data = test::block(c, {8, 8, 8});
        SerialRun run(c, data);
        auto& p = run->particles();
        const double length = 7e-3;
        for (std::size_t i = 0; i < p.n_owned; ++i) {
            const Vec3& x = p.x0[i];
            p.u[i] = {1e-7 * std::sin(M_PI * x[2] / length),
                      0.5e-7 * std::cos(M_PI * x[0] / length),
                      1e-7 * std::sin(M_PI * x[1] / length)};
        }
        const auto tr = run_energy(run, 10000, 50);
        INFO("form " << to_string(form) << ": max drift " << tr.max_drift
                     << " at dt = " << run->dt() / run->time_step().critical << " dt_crit");
        CHECK(tr.max_drift < 1e-3);
    }
}

TEST_CASE("Bloch analysis of SC-18 with the real force routine", "[physics][bloch]") {
    // D(k) from the response of a periodic 8³ block to cos and sin plane waves at particle 0
    // (at the origin): D e_c = (K cos)_0 + i (K sin)_0.
    for (double nu : {-0.5, 0.0, 0.2, 0.25, 0.3, 0.35}) {
        auto c = unit_config(nu, ShearForm::Energy);
        const std::array<int, 3> n{8, 8, 8};
        test::make_periodic(c, n, {true, true, true});
        const auto data = test::block(c, n, {true, true, true});
        SerialRun run(c, data);
        const auto& p = run->particles();
        REQUIRE(p.gid[0] == 0);
        REQUIRE(norm(p.x0[0]) == 0.0);
        const double kn = run->bonds().params[0].kn;
        double lmax = 0, lmin = 1e300, lmin_ratio = 1e300;
        std::vector<Vec3> x(p.n_owned), kx;
        for (int a = 0; a < 8; ++a) {
            for (int b = 0; b < 8; ++b) {
                for (int g = 0; g < 8; ++g) {
                    if (a + b + g == 0)
                        continue;
                    const Vec3 k{2 * M_PI * a / 8, 2 * M_PI * b / 8, 2 * M_PI * g / 8};
                    std::vector<std::vector<double>> m(6, std::vector<double>(6, 0.0));
                    for (int comp = 0; comp < 3; ++comp) {
                        for (int part = 0; part < 2; ++part) {
                            for (std::size_t i = 0; i < p.n_owned; ++i) {
                                const double ph = dot(k, p.x0[i]);
                                x[i] = Vec3{};
                                x[i][comp] = part == 0 ? std::cos(ph) : std::sin(ph);
                            }
                            run->apply_stiffness(x, kx);
                            for (int r = 0; r < 3; ++r) {
                                // [[A, −B], [B, A]] with D = A + iB.
                                if (part == 0) {
                                    m[r][comp] = kx[0][r];
                                    m[r + 3][comp + 3] = kx[0][r];
                                } else {
                                    m[r + 3][comp] = kx[0][r];
                                    m[r][comp + 3] = -kx[0][r];
                                }
                            }
                        }
                    }
                    double asym = 0;
                    for (int r = 0; r < 6; ++r)
                        for (int s = 0; s < 6; ++s)
                            asym = std::max(asym, std::fabs(m[r][s] - m[s][r]));
                    CHECK(asym < 1e-9 * kn); // Hermitian: the energy form is conservative
                    const auto ev = symmetric_eigenvalues(m);
                    lmax = std::max(lmax, ev.back());
                    lmin = std::min(lmin, ev.front());
                    lmin_ratio = std::min(lmin_ratio, ev.front() / dot(k, k));
                }
            }
        }
        INFO("nu " << nu << ": lambda_max/k_n = " << lmax / kn
                   << ", min lambda/|k|^2 = " << lmin_ratio);
        CHECK(lmin > 0); // no unstable or zero-energy mode at k ≠ 0, even for ν > 1/4
        if (nu >= 0) {
            // ω²_max = 12 k_n/m at k = (π, 0, 0) (m = 1): Δt_crit = √(m / (3 k_n)).
            CHECK(lmax / kn == Approx(12.0).epsilon(1e-9));
            CHECK(run->time_step().critical == Approx(2.0 / std::sqrt(lmax)).epsilon(1e-9));
        } else {
            CHECK(lmax / kn > 12.0); // ν < 0: the shear springs raise the top of the spectrum
            CHECK(run->time_step().critical < 2.0 / std::sqrt(12.0 * kn) * 1.0);
        }
    }
}

TEST_CASE("time step: bounded at 0.9 and 0.98 dt_crit, refused above it", "[physics][dt]") {
    auto c = unit_config(0.2, ShearForm::Energy);
    const std::array<int, 3> n{6, 6, 6};
    test::make_periodic(c, n, {true, true, true});
    const auto data = test::block(c, n, {true, true, true});
    double crit = 0;
    {
        SerialRun probe(c, data);
        crit = probe->time_step().critical;
        CHECK(crit == Approx(std::sqrt(1.0 / (3.0 * probe->bonds().params[0].kn))));
        CHECK(probe->dt() == Approx(0.5 * crit)); // default dt_safety
    }
    for (double f : {0.9, 0.98, 1.0}) {
        c.solver.dt = f * crit;
        SerialRun run(c, data);
        perturb(run->particles(), 1e-6, 7);
        const auto tr = run_energy(run, 3000, 100);
        INFO("dt = " << f << " dt_crit: energy ratio " << tr.final_ratio);
        CHECK(tr.max_drift <
              1e-6); // bounded: conserved (a divergent run grows by orders of magnitude)
    }
    c.solver.dt = 1.01 * crit;
    try {
        SerialRun run(c, data);
        FAIL("a dt above the limit was accepted");
    } catch (const Error& e) {
        CHECK(e.code() == ErrorCode::Unstable);
        const std::string msg = e.what();
        CHECK(msg.find("solver.dt") != std::string::npos);
        CHECK(msg.find("dt_crit") != std::string::npos);
        std::ostringstream limit;
        limit.precision(6);
        limit << crit;
        CHECK(msg.find(limit.str()) != std::string::npos);
    }
}

TEST_CASE("supported Poisson's ratios: an elastic block with holes diverges just above 1/4, "
          "and the run says so",
          "[physics][nu-range][holed]") {
    // 10 % of the particles of a 6^3 block removed (seed 1: a particle is left with 2 bonds):
    // bounded at nu = 1/4 (k_s = 0, the energy is a sum of non-negative terms), divergent at
    // 0.26 and at the 0.34 the elastic limit used to allow. divergence() reports the first
    // history row whose energy passes the runaway bound, naming the step.
    const HoledRun at_limit = holed_run(kMaxPoissonElastic, 6, 1, 20000, 500);
    INFO("nu 0.25: ratio " << at_limit.ratio << ", " << at_limit.divergence);
    CHECK(at_limit.divergence.empty());
    CHECK(at_limit.ratio < 1.2);
    for (double nu : {0.26, 0.34}) {
        const HoledRun r = holed_run(nu, 6, 1, 20000, 500);
        INFO("nu " << nu << ": " << r.divergence);
        CHECK(r.steps_run < 20000); // stopped at the row that showed it
        const std::string at = "the run diverged at step " + std::to_string(r.steps_run - 1);
        CHECK(r.divergence.find(at) != std::string::npos);
        CHECK(r.divergence.find("exceed the runaway bound") != std::string::npos);
    }
}

TEST_CASE("divergence(): a non-finite history value, or energy past the runaway bound",
          "[physics][diverged]") {
    auto c = unit_config(0.2, ShearForm::Energy);
    const auto data = test::block(c, {4, 4, 4});
    SerialRun run(c, data);
    // Σ E V = 1 Pa × 64 m^3 (unit cells), nothing moving: the bound is 10^4 × 64 J.
    CHECK(run->runaway_energy() == Approx(Simulation::kRunawayFactor * 64.0));
    run->step(true);
    HistoryRow row = run->history_row();
    CHECK(run->divergence(row).empty());
    row.values[1] = -0.6 * run->runaway_energy();
    row.values[0] = 0.5 * run->runaway_energy();
    CHECK(run->divergence(row).find("the run diverged at step 0") != std::string::npos);
    row.values = {0, 0, 0, std::numeric_limits<double>::quiet_NaN()};
    CHECK(run->divergence(row).find("broken_bonds is nan") != std::string::npos);
}

TEST_CASE("supported Poisson's ratios: perturbed dynamic runs", "[physics][nu-range]") {
    // A damaged lattice (30 % of bonds removed at random) and intact shapes, perturbed at rest,
    // no damping: a stable configuration keeps its energy, an unstable one grows exponentially.
    auto damaged = [](double nu, ShearForm form) {
        auto c = unit_config(nu, form);
        auto data = test::block(c, {6, 6, 6});
        remove_bonds(data, 0.3, 11);
        SerialRun run(c, data);
        perturb(run->particles(), 1e-6, 3);
        return run_energy(run, 20000, 500).final_ratio;
    };
    SECTION("energy form: bounded up to nu = 1/4 with broken bonds, divergent above") {
        for (double nu : {-0.5, 0.0, 0.2, 0.25}) {
            const double r = damaged(nu, ShearForm::Energy);
            INFO("nu " << nu << ": energy ratio " << r);
            CHECK(r < 1.2);
        }
        const double r = damaged(0.3, ShearForm::Energy);
        INFO("nu 0.3 (k_s < 0) with broken bonds: energy ratio " << r);
        CHECK(!(r < 1e3)); // grows by orders of magnitude (or overflows): refused for breakable
    }
    SECTION("energy form, intact lattices: bounded up to nu = 0.35 (not a supported range: "
            "holes break it, below)") {
        for (double nu : {0.3, 0.35}) {
            auto c = unit_config(nu, ShearForm::Energy);
            // A block and a disc (irregular surface bond sets).
            LatticeSpec disc;
            disc.spacing = 1.0;
            disc.box_min = {-4, -4, 0};
            disc.box_max = {4, 4, 3};
            Region cyl;
            cyl.shape = RegionShape::Cylinder;
            cyl.center = {0, 0, 0};
            cyl.axis = 2;
            cyl.radius = 4.0;
            disc.keep.push_back(cyl);
            for (const ModelData& data : {test::block(c, {6, 6, 6}), build_lattice(disc)}) {
                SerialRun run(c, data);
                perturb(run->particles(), 1e-6, 5);
                const double r = run_energy(run, 20000, 500).final_ratio;
                INFO("nu " << nu << ", " << data.particles.size() << " particles: ratio " << r);
                CHECK(r < 1.2);
            }
        }
    }
    SECTION("pairwise form (seed eq. 5 as a pair force) flutters where the energy form does not") {
        // Not conservative on incomplete bond shells: complex eigenvalues, exponential growth.
        const double r_damaged = damaged(0.2, ShearForm::Pairwise);
        INFO("pairwise, nu 0.2, 30 % bonds removed: energy ratio " << r_damaged);
        CHECK(!(r_damaged < 1e3));
        auto c = unit_config(0.0, ShearForm::Pairwise);
        const auto data = test::block(c, {6, 6, 6});
        SerialRun run(c, data);
        perturb(run->particles(), 1e-6, 3);
        const double r_intact = run_energy(run, 40000, 1000).final_ratio;
        INFO("pairwise, nu 0, intact block: energy ratio " << r_intact);
        CHECK(!(r_intact < 1e3));
    }
}

// The sweep behind kMaxPoissonElastic (docs/PHYSICS.md, "Supported Poisson's ratios"): elastic
// blocks with 10 % of their particles removed at random, several sizes and seeds, over ν.
// Hidden (minutes): ./test_stability "[nu-sweep]"
TEST_CASE("nu sweep: elastic blocks with 10 % of the particles removed", "[.][nu-sweep]") {
    int unbounded_at_limit = 0;
    for (double nu : {0.25, 0.26, 0.28, 0.30, 0.32, 0.34}) {
        for (int n : {6, 8}) {
            for (std::uint64_t seed : {1, 2, 3}) {
                const HoledRun r = holed_run(nu, n, seed, 20000, 500);
                const bool bounded = r.divergence.empty() && r.ratio < 1.2;
                std::printf("nu %.2f n %2d seed %llu: %s ratio %.6g%s\n", nu, n,
                            (unsigned long long)seed, bounded ? "bounded " : "DIVERGES", r.ratio,
                            r.divergence.empty() ? "" : (" (" + r.divergence + ")").c_str());
                std::fflush(stdout);
                if (nu <= kMaxPoissonElastic && !bounded)
                    ++unbounded_at_limit;
            }
        }
    }
    CHECK(unbounded_at_limit == 0);
}
