#pragma once
// Helpers for physics tests: small lattice models built in memory and run serially.

#include <memory>

#include "dlsm/model/lattice.hpp"
#include "dlsm/model/model_config.hpp"
#include "dlsm/physics/local_model.hpp"
#include "dlsm/physics/simulation.hpp"

namespace dlsm::test {

// One material, SC-18 unless told otherwise, spacing d, no boundaries, `steps` steps.
inline ModelConfig elastic_config(double e, double nu, double rho, double d,
                                  LatticeType lattice = LatticeType::SC18) {
    ModelConfig c;
    c.name = "test";
    c.lattice.type = lattice;
    c.lattice.spacing = d;
    if (lattice == LatticeType::Random)
        c.lattice.cutoff = 1.5 * d;
    MaterialConfig m;
    m.name = "rock";
    m.youngs_modulus = e;
    m.poisson_ratio = nu;
    m.density = rho;
    c.materials.push_back(m);
    c.solver.steps = 1;
    c.output.probes.clear();
    return c;
}

// n[0] × n[1] × n[2] sites at spacing d from the origin; periodic directions wrap.
inline ModelData block(const ModelConfig& c, std::array<int, 3> n,
                       std::array<bool, 3> periodic = {false, false, false}) {
    LatticeSpec s;
    s.type = c.lattice.type;
    s.spacing = c.lattice.spacing;
    s.cutoff = c.lattice.cutoff;
    s.periodic = periodic;
    const double d = c.lattice.spacing;
    const double a = c.lattice.type == LatticeType::FCC12 ? d * std::sqrt(2.0) : d;
    for (int k = 0; k < 3; ++k) {
        s.box_min[k] = 0;
        // Periodic: the period is n cells; otherwise sites 0..n−1.
        s.box_max[k] = periodic[k] ? n[k] * a : (n[k] - 1) * a;
    }
    return build_lattice(s);
}

// Makes the config periodic over the block built by block(..., periodic).
inline void make_periodic(ModelConfig& c, std::array<int, 3> n, std::array<bool, 3> periodic) {
    const double d = c.lattice.spacing;
    const double a = c.lattice.type == LatticeType::FCC12 ? d * std::sqrt(2.0) : d;
    c.domain.periodic = periodic;
    c.domain.box_min = Vec3{0, 0, 0};
    Vec3 hi{};
    for (int k = 0; k < 3; ++k)
        hi[k] = periodic[k] ? n[k] * a : (n[k] - 1) * a + a;
    c.domain.box_max = hi;
}

struct SerialRun {
    physics::SelfComm comm;
    std::unique_ptr<physics::Simulation> sim;
    SerialRun(const ModelConfig& c, const ModelData& d) {
        sim = std::make_unique<physics::Simulation>(c, physics::make_serial_model(c, d), comm);
    }
    physics::Simulation* operator->() { return sim.get(); }
};

inline Region face(int axis, int side, double depth) {
    Region r;
    r.shape = RegionShape::Face;
    r.axis = axis;
    r.side = side;
    r.depth = depth;
    return r;
}

inline BoundaryConfig fixed(const std::string& name, Region region, std::array<bool, 3> comps) {
    BoundaryConfig b;
    b.name = name;
    b.type = BoundaryType::Fixed;
    b.region = region;
    b.components = comps;
    return b;
}

// A Velocity boundary: `region` moves at `velocity` in `comps` (from t = 0, no end).
inline BoundaryConfig velocity(const std::string& name, Region region, Vec3 velocity,
                               std::array<bool, 3> comps = {true, true, true}) {
    BoundaryConfig b;
    b.name = name;
    b.type = BoundaryType::Velocity;
    b.region = region;
    b.velocity = velocity;
    b.components = comps;
    return b;
}

} // namespace dlsm::test
