// The parallel solver against the serial one (issue 3, tests 1, 2 and 5), in one MPI job run at
// 1, 2, 4 and 8 ranks. Every rank also runs the whole model alone (SelfComm) as the reference;
// the distributed run must reproduce it bit for bit — every displacement, velocity, strain and
// damage bit and the broken-bond count — for each process grid and thread count tried.
#include <catch2/catch.hpp>
#include <mpi.h>
#include <omp.h>

#include <cstring>
#include <map>

#include "../solver/support.hpp"
#include "dlsm/parallel/mpi_comm.hpp"
#include "dlsm/physics/local_model.hpp"

using namespace dlsm;
using namespace dlsm::physics;

namespace {

// A fracture problem: a brittle, frictional block pulled apart fast enough to break bonds,
// with broken bonds acting as contacts and new contacts searched for.
struct Problem {
    ModelConfig config;
    ModelData data;
};

// Frictionless, the bond pass takes the structured kernels (friction slip needs the general
// loops), and regular particles the regular form of τ, in the vector kernel inside a rank's
// block (rows of ≥ 8 interior particles: 12 along x) and in the scalar one next to its
// boundary (or, next to a cut along z, in the vector kernel with the partners across the cut
// at the ghost plane's offsets: classes 5 and 6): which one depends on the layout, the bits
// must not.
Problem fracture_problem(std::array<bool, 3> periodic = {false, false, false},
                         double friction = 0.5) {
    Problem pr;
    auto& c = pr.config;
    c = test::elastic_config(36e9, 0.2, 2450, 1e-3);
    c.materials[0].normal.type = LawType::Brittle;
    c.materials[0].normal.u_ult = 2e-7;
    c.materials[0].friction = friction;
    c.solver.new_contacts = true;
    c.solver.contact_interval = 7;
    const std::array<int, 3> n{friction > 0 ? 7 : 12, 6, 10};
    if (periodic[0] || periodic[1] || periodic[2])
        test::make_periodic(c, n, periodic);
    c.boundaries.push_back(test::fixed("bottom", test::face(2, -1, 0.5e-3), {true, true, true}));
    BoundaryConfig top = test::velocity("top", test::face(2, +1, 0.5e-3), {0.05, 0, 0.4});
    top.end = 4e-5;
    top.area = double(n[0] * n[1]) * 1e-6;
    c.boundaries.push_back(top);
    c.output.probes.push_back({"p", {3e-3, 3e-3, 5e-3}});
    pr.data = test::block(c, n, periodic);
    return pr;
}

struct State {
    Vec3 u, v;
    Sym6 strain;
    std::vector<std::uint8_t> bonds; // bond states in partner order
};

std::map<std::int64_t, State> owned_state(const Simulation& sim) {
    std::map<std::int64_t, State> out;
    const auto& p = sim.particles();
    const auto& b = sim.bonds();
    for (std::size_t i = 0; i < p.n_owned; ++i) {
        State s{p.u[i], p.v[i], p.strain[i], {}};
        for (std::uint32_t k = b.offset[i]; k < b.offset[i + 1]; ++k)
            s.bonds.push_back(b.state[k]);
        out.emplace(p.gid[i], s);
    }
    return out;
}

bool same_bits(const State& a, const State& b) {
    return std::memcmp(&a.u, &b.u, sizeof a.u) == 0 && std::memcmp(&a.v, &b.v, sizeof a.v) == 0 &&
           std::memcmp(&a.strain, &b.strain, sizeof a.strain) == 0 && a.bonds == b.bonds;
}

struct RunResult {
    std::map<std::int64_t, State> state;
    std::int64_t broken = 0;
    std::vector<double> history;
    std::int64_t alt_at_start = 0; // particles in the vector kernels at the other offset set
};

RunResult run(const Problem& pr, Comm& comm, const std::array<int, 3>& dims, int steps) {
    const std::array<int, 3> coords{comm.rank() % dims[0], (comm.rank() / dims[0]) % dims[1],
                                    comm.rank() / (dims[0] * dims[1])};
    Simulation sim(pr.config, make_local_model(pr.config, pr.data, dims, coords), comm);
    RunResult r;
    r.alt_at_start =
        comm.sum_of(std::int64_t(sim.structured_particles(5) + sim.structured_particles(6)));
    for (int s = 0; s < steps; ++s)
        sim.step(s + 1 == steps);
    r.history = sim.history_row().values;
    sim.update_strain();
    r.state = owned_state(sim);
    r.broken = sim.broken_bonds();
    return r;
}

// Every rank agrees (reduce before REQUIRE so all ranks take the same branch).
bool all_ranks(Comm& comm, bool ok) {
    return !comm.any(!ok);
}

} // namespace

TEST_CASE("parallel runs reproduce the serial run bit for bit", "[Parallel][determinism]") {
    parallel::MpiComm comm;
    const int np = comm.size();
    const int steps = 900;
    set_min_threaded_particles(0); // a small model, but the threaded loops must run
    struct Variant {
        std::array<bool, 3> periodic;
        double friction;
    };
    for (const Variant& var :
         {Variant{{false, false, false}, 0.5}, Variant{{true, false, false}, 0.5},
          Variant{{false, false, false}, 0.0}}) {
        const Problem pr = fracture_problem(var.periodic, var.friction);
        SelfComm self;
        omp_set_num_threads(1);
        const RunResult serial = run(pr, self, {1, 1, 1}, steps);
        INFO("periodic x: " << var.periodic[0] << ", friction " << var.friction
                            << ", broken bonds (serial) " << serial.broken);
        REQUIRE(serial.broken > 20); // the problem fractures

        std::vector<std::array<int, 3>> grids;
        if (np == 1)
            grids = {{1, 1, 1}};
        if (np == 2)
            grids = {{2, 1, 1}, {1, 1, 2}};
        if (np == 4)
            grids = {{2, 2, 1}, {4, 1, 1}, {1, 1, 4}};
        if (np == 8)
            grids = {{2, 2, 2}};
        for (const auto& dims : grids) {
            for (int threads : {1, 2}) {
                omp_set_num_threads(threads);
                const RunResult par = run(pr, comm, dims, steps);
                INFO("grid " << dims[0] << "x" << dims[1] << "x" << dims[2] << ", " << threads
                             << " threads");
                bool ok = true;
                std::int64_t mismatched = 0;
                for (const auto& [gid, st] : par.state) {
                    const auto it = serial.state.find(gid);
                    if (it == serial.state.end() || !same_bits(st, it->second))
                        ++mismatched;
                }
                ok = mismatched == 0;
                CHECK(all_ranks(comm, ok));
                CHECK(par.broken == serial.broken);
                // Histories use reproducible sums: identical too.
                CHECK(par.history == serial.history);
                // Every particle owned exactly once (test 5).
                const auto owned = comm.sum_of(std::int64_t(par.state.size()));
                CHECK(owned == std::int64_t(pr.data.particles.size()));
                // the planes next to a cut along z run as vectors (frictionless: structured)
                if (var.friction == 0 && !var.periodic[0] && dims[2] > 1)
                    CHECK(par.alt_at_start > 0);
            }
        }
    }
}

TEST_CASE("halo: every ghost holds its owner's value after each exchange", "[Parallel][halo]") {
    parallel::MpiComm comm;
    const int np = comm.size();
    // A thin slab (5 sites along x) and an L shape leave thin and empty subdomains.
    auto c = test::elastic_config(1e9, 0.2, 1000, 1.0);
    LatticeSpec spec;
    spec.spacing = 1.0;
    spec.box_min = {0, 0, 0};
    spec.box_max = {4, 5, 5};
    Region cut;
    cut.shape = RegionShape::Box;
    cut.min = {2.5, -1, 2.5};
    cut.max = {9, 9, 9};
    spec.holes.push_back(cut); // the upper x half above z = 2.5 is empty
    const ModelData data = build_lattice(spec);
    std::vector<std::array<int, 3>> grids{{np, 1, 1}, {1, np, 1}, {1, 1, np}};
    if (np == 4)
        grids.push_back({2, 1, 2});
    if (np == 8)
        grids.push_back({2, 2, 2});
    for (const auto& dims : grids) {
        const std::array<int, 3> coords{comm.rank() % dims[0], (comm.rank() / dims[0]) % dims[1],
                                        comm.rank() / (dims[0] * dims[1])};
        Simulation sim(c, make_local_model(c, data, dims, coords), comm);
        auto& p = sim.particles();
        auto value = [](std::int64_t gid, int k) { return double(gid) * 10.0 + k + 0.25; };
        for (std::size_t i = 0; i < p.n_owned; ++i) {
            for (int k = 0; k < 3; ++k)
                p.u[i][k] = value(p.gid[i], k);
        }
        sim.halo().forward_displacement(p, comm, false);
        bool ok = true;
        for (std::size_t i = p.n_owned; i < p.size(); ++i) {
            for (int k = 0; k < 3; ++k)
                ok = ok && p.u[i][k] == value(p.gid[i], k);
        }
        // Strain (6 values) and W of the energy shear form: its symmetric part (6, stored
        // component-major) and its skew part (3, held by the owner only where A⁻¹ is
        // anisotropic: zero elsewhere, and so on the ghosts).
        REQUIRE(p.uses_shear_w);
        auto skew = [&](std::int64_t gid, bool held) {
            return held ? Vec3{value(gid, 30), value(gid, 31), value(gid, 32)} : Vec3{};
        };
        std::vector<std::int64_t> held(data.particles.size(), 0);
        std::int64_t n_held = 0;
        for (std::size_t i = 0; i < p.n_owned; ++i) {
            Sym6 e, s;
            for (int k = 0; k < 6; ++k)
                e[std::size_t(k)] = value(p.gid[i], 10 + k);
            for (int k = 0; k < 6; ++k)
                s[std::size_t(k)] = value(p.gid[i], 20 + k);
            p.strain[i] = e;
            held[std::size_t(p.gid[i])] = p.shear_w.is_held(i) ? 1 : 0;
            n_held += held[std::size_t(p.gid[i])];
            p.shear_w.set(i, s, skew(p.gid[i], true));
        }
        comm.max(held.data(),
                 int(held.size())); // every rank learns which particles their owners hold
        sim.halo().forward_strain(p, comm);
        sim.halo().forward_shear_state(p, comm);
        for (std::size_t i = p.n_owned; i < p.size(); ++i) {
            const Sym6 e = p.strain[i];
            const Sym6 s = p.shear_w.sym_of(i);
            const Vec3 k = p.shear_w.skew_value(i);
            for (int c = 0; c < 6; ++c)
                ok = ok && e[std::size_t(c)] == value(p.gid[i], 10 + c);
            for (int c = 0; c < 6; ++c)
                ok = ok && s[std::size_t(c)] == value(p.gid[i], 20 + c);
            ok = ok && k == skew(p.gid[i], held[std::size_t(p.gid[i])] != 0);
        }
        // (the block's surface particles have an anisotropic A⁻¹)
        CHECK(comm.sum_of(n_held) > 0);
        INFO("grid " << dims[0] << "x" << dims[1] << "x" << dims[2] << ": " << p.n_owned
                     << " owned, " << p.n_ghost() << " ghosts on rank " << comm.rank());
        CHECK(all_ranks(comm, ok));
        // Every bond partner is present (the constructor would have thrown otherwise) and the
        // number of bond copies over all ranks is twice the bond count.
        CHECK(comm.sum_of(std::int64_t(sim.bonds().size())) == 2 * std::int64_t(data.bonds.size()));
    }
}

TEST_CASE("the automatic process grid has the least ghost volume", "[Parallel][grid]") {
    DomainConfig open;
    Bounds slab{{0, 0, 0}, {400e-3, 5e-3, 200e-3}}; // the TBM slab
    CHECK(choose_grid(8, slab, open, 1.5e-3) == std::array<int, 3>{4, 1, 2});
    CHECK(choose_grid(2, slab, open, 1.5e-3) ==
          std::array<int, 3>{2, 1, 1}); // half the area of 1x1x2
    // Equal areas (4x1x1 and 2x1x2: three x cross-sections or one of each): the one that cuts
    // fewer lattice rows, i.e. the most cuts along z, then y.
    CHECK(choose_grid(4, slab, open, 1.5e-3) == std::array<int, 3>{2, 1, 2});
    Bounds cube{{0, 0, 0}, {1, 1, 1}};
    CHECK(choose_grid(8, cube, open, 0.01) == std::array<int, 3>{2, 2, 2});
    CHECK(choose_grid(1, cube, open, 0.01) == std::array<int, 3>{1, 1, 1});
    CHECK(choose_grid(2, cube, open, 0.01) == std::array<int, 3>{1, 1, 2});
    CHECK(choose_grid(4, cube, open, 0.01) == std::array<int, 3>{1, 2, 2});
    CHECK(choose_grid(6, cube, open, 0.01) == std::array<int, 3>{1, 2, 3});
    Bounds tall{{0, 0, 0}, {1, 1, 3}};
    CHECK(choose_grid(3, tall, open, 0.01) == std::array<int, 3>{1, 1, 3}); // least area anyway
}
