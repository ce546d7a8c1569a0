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

// Bits, not values (-0.0 differs from +0.0).
bool same_bits(const State& a, const State& b) {
    // NOLINTBEGIN(bugprone-suspicious-memory-comparison)
    return std::memcmp(&a.u, &b.u, sizeof a.u) == 0 && std::memcmp(&a.v, &b.v, sizeof a.v) == 0 &&
           std::memcmp(&a.strain, &b.strain, sizeof a.strain) == 0 && a.bonds == b.bonds;
    // NOLINTEND(bugprone-suspicious-memory-comparison)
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

namespace {

// Two frictional blocks with a gap of one lattice plane (never bonded across it), the upper
// one thrown down and sideways onto the lower: contacts with slip within a few hundred steps,
// across rank cuts and (periodic x) periodic images.
Problem collision_problem(std::array<bool, 3> periodic) {
    Problem pr;
    auto& c = pr.config;
    c = test::elastic_config(36e9, 0.2, 2450, 1e-3);
    c.materials[0].normal.type = LawType::Brittle;
    c.materials[0].normal.u_ult = 2e-6;
    c.materials[0].friction = 0.5;
    c.solver.new_contacts = true;
    c.solver.contact_interval = 7;
    const std::array<int, 3> n{8, 6, 11};
    if (periodic[0] || periodic[1] || periodic[2])
        test::make_periodic(c, n, periodic);
    Region upper;
    upper.shape = RegionShape::Box;
    upper.min = {-1, -1, 5.5e-3};
    upper.max = {1, 1, 1};
    c.initial.push_back({upper, {4.0, 0, -30.0}, {}});
    c.output.probes.push_back({"p", {3e-3, 3e-3, 6e-3}});
    LatticeSpec s;
    s.spacing = 1e-3;
    s.periodic = periodic;
    for (int k = 0; k < 3; ++k)
        s.box_max[k] = periodic[k] ? n[k] * 1e-3 : (n[k] - 1) * 1e-3;
    Region gap;
    gap.shape = RegionShape::Box;
    gap.min = {-1, -1, 4.5e-3};
    gap.max = {1, 1, 5.5e-3};
    s.holes.push_back(gap);
    pr.data = build_lattice(s);
    return pr;
}

// What a checkpoint keeps of a rank (the driver's Run::checkpoint, without the file), as copies.
struct Saved {
    std::int64_t step = 0;
    std::vector<Vec3> u, v, bond_slip, contact_slip, contact_u_at_build;
    std::vector<std::int32_t> bond_state;
    std::vector<double> damage_n, damage_s;
    std::int64_t contacts_built_step = -1;
    std::vector<std::int64_t> contact_offset, contact_partner;
    std::vector<std::array<std::int32_t, 3>> contact_image;
    std::size_t contacts = 0, slipping = 0; // contacts, and those with slip ≠ 0
};

Saved save(const Simulation& sim) {
    const auto& p = sim.particles();
    const auto& b = sim.bonds();
    const auto& c = sim.contacts();
    const std::size_t n = p.n_owned;
    Saved s;
    s.step = sim.step_index();
    s.u.assign(p.u.begin(), p.u.begin() + std::ptrdiff_t(n));
    s.v.assign(p.v.begin(), p.v.begin() + std::ptrdiff_t(n));
    s.bond_slip = b.slip;
    s.bond_state.assign(b.state.begin(), b.state.end());
    s.damage_n = b.damage_n.empty() ? std::vector<double>(b.size(), 0.0) : b.damage_n;
    s.damage_s = b.damage_s.empty() ? std::vector<double>(b.size(), 0.0) : b.damage_s;
    s.contacts_built_step = c.built_step;
    s.contact_offset.assign(c.offset.begin(), c.offset.end());
    s.contact_partner = c.partner_gid;
    for (const Image& img : c.partner_image)
        s.contact_image.push_back({img[0], img[1], img[2]});
    s.contact_slip = c.slip;
    s.contact_u_at_build = c.u_at_build;
    s.contacts = c.size();
    for (const Vec3& slip : c.slip)
        s.slipping += slip != Vec3{};
    return s;
}

void restore(Simulation& sim, const Saved& s) {
    // (in two chunks, as a checkpoint's columns may come)
    const std::size_t half = s.bond_state.size() / 2;
    for (std::size_t first : {std::size_t(0), half}) {
        const std::size_t count = first == 0 ? half : s.bond_state.size() - half;
        sim.restore_bond_states(first, std::span(s.bond_state).subspan(first, count));
        sim.restore_damage_n(first, std::span(s.damage_n).subspan(first, count));
        sim.restore_damage_s(first, std::span(s.damage_s).subspan(first, count));
    }
    RestartState r;
    r.step = s.step;
    r.u = s.u;
    r.v = s.v;
    r.bond_slip = s.bond_slip;
    r.contacts_built_step = s.contacts_built_step;
    r.contact_offset = s.contact_offset;
    r.contact_partner = s.contact_partner;
    r.contact_image = s.contact_image;
    r.contact_slip = s.contact_slip;
    r.contact_u_at_build = s.contact_u_at_build;
    sim.restore(r);
}

} // namespace

TEST_CASE("a restored simulation continues bit for bit, contacts included", "[Parallel][restart]") {
    parallel::MpiComm comm;
    const int np = comm.size();
    const int steps = 600, at = 270; // (270: not a multiple of the contact interval, 7)
    set_min_threaded_particles(0);
    omp_set_num_threads(1);
    std::vector<std::array<int, 3>> grids{{np, 1, 1}};
    if (np == 2)
        grids.push_back({1, 1, 2});
    if (np == 4)
        grids.push_back({2, 1, 2});
    for (const std::array<bool, 3> periodic :
         {std::array<bool, 3>{false, false, false}, std::array<bool, 3>{true, false, false}}) {
        const Problem pr = collision_problem(periodic);
        for (const auto& dims : grids) {
            const std::array<int, 3> coords{comm.rank() % dims[0],
                                            (comm.rank() / dims[0]) % dims[1],
                                            comm.rank() / (dims[0] * dims[1])};
            INFO("periodic x: " << periodic[0] << ", grid " << dims[0] << "x" << dims[1] << "x"
                                << dims[2]);
            const RunResult whole = run(pr, comm, dims, steps);
            Simulation first(pr.config, make_local_model(pr.config, pr.data, dims, coords), comm);
            for (int s = 0; s < at; ++s)
                first.step(false);
            const Saved saved = save(first);
            // the state restored has contacts, with slip
            CHECK(comm.sum_of(std::int64_t(saved.contacts)) > 0);
            CHECK(comm.sum_of(std::int64_t(saved.slipping)) > 0);
            Simulation second(pr.config, make_local_model(pr.config, pr.data, dims, coords), comm);
            restore(second, saved);
            CHECK(second.step_index() == at);
            for (int s = at; s < steps; ++s)
                second.step(s + 1 == steps);
            const std::vector<double> history = second.history_row().values;
            second.update_strain();
            const auto state = owned_state(second);
            std::int64_t mismatched = 0;
            for (const auto& [gid, st] : state) {
                const auto it = whole.state.find(gid);
                if (it == whole.state.end() || !same_bits(st, it->second))
                    ++mismatched;
            }
            CHECK(comm.sum_of(mismatched) == 0);
            CHECK(all_ranks(comm, state.size() == whole.state.size()));
            CHECK(second.broken_bonds() == whole.broken);
            CHECK(all_ranks(comm, history == whole.history));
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
