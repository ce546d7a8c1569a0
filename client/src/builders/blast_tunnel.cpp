// `dlsm model blast-tunnel` (blast_tunnel.hpp).
#include "builders/blast_tunnel.hpp"

#include <cmath>

namespace dlsm::builders {

namespace {

constexpr double kPi = 3.14159265358979323846;

void check_inside(double value, double lo, double hi, const char* option) {
    if (!(std::isfinite(value) && value >= lo && value <= hi)) {
        refuse(std::string(option) + " " + num(value) + ": must lie in the block, [" + num(lo) +
               ", " + num(hi) + "] m");
    }
}

} // namespace

std::array<GridAxis, 3> blast_tunnel_grid(const BlastTunnelOptions& o, double d) {
    return block_grid(o.size, d);
}

BuiltModel build_blast_tunnel(const BlastTunnelOptions& o) {
    const double r_tunnel = 0.5 * o.tunnel_diameter;
    const double d = resolve_spacing(o.resolution, kBlastSpacing, [&](double s) {
        const auto g = blast_tunnel_grid(o, s);
        const double hole = kPi * r_tunnel * r_tunnel / (s * s) * static_cast<double>(g[1].n);
        return static_cast<double>(g[0].n) * static_cast<double>(g[1].n) *
                   static_cast<double>(g[2].n) -
               hole;
    });
    const std::array<GridAxis, 3> g = blast_tunnel_grid(o, d);
    const double lx = g[0].extent(), lz = g[2].extent();
    const double ymid = 0.5 * g[1].extent();

    // Option checks: geometry inside the block and in order.
    if (!(std::isfinite(o.tunnel_diameter) && o.tunnel_diameter > 0))
        refuse("--tunnel-diameter " + num(o.tunnel_diameter) + ": must be > 0 (m)");
    check_inside(o.tunnel_x - r_tunnel, 0, lx, "--tunnel-x - diameter/2");
    check_inside(o.tunnel_x + r_tunnel, 0, lx, "--tunnel-x + diameter/2");
    check_inside(o.tunnel_z - r_tunnel, 0, lz, "--tunnel-z - diameter/2");
    check_inside(o.tunnel_z + r_tunnel, 0, lz, "--tunnel-z + diameter/2");
    check_inside(o.charge_zmin, 0, lz, "--charge-zmin");
    check_inside(o.charge_zmax, 0, lz, "--charge-zmax");
    if (!(o.charge_zmax > o.charge_zmin))
        refuse("--charge-zmax " + num(o.charge_zmax) + ": must be above --charge-zmin " +
               num(o.charge_zmin) + " (m)");
    check_inside(o.weak_x, 0, lx, "--weak-x");
    check_inside(o.probe_x, 0, lx, "--probe-x");
    check_inside(o.probe_z, 0, lz, "--probe-z");
    if (!(std::isfinite(o.weak_width) && o.weak_width > 0))
        refuse("--weak-width " + num(o.weak_width) + ": must be > 0 (m)");
    if (!(std::isfinite(o.weak_ratio) && o.weak_ratio > 0))
        refuse("--weak-ratio " + num(o.weak_ratio) +
               ": must be > 0 (the paper: 1.0, 0.5, 0.1, "
               "0.01)");
    if (!(std::isfinite(o.peak) && o.peak > 0))
        refuse("--peak " + num(o.peak) + ": must be > 0 (Pa)");
    if (!(std::isfinite(o.rise) && o.rise > 0))
        refuse("--rise " + num(o.rise) + ": must be > 0 (s)");
    if (!(std::isfinite(o.pulse_duration) && o.pulse_duration > o.rise))
        refuse("--pulse-duration " + num(o.pulse_duration) + ": must be longer than --rise " +
               num(o.rise) + " (s)");

    BuiltModel model;
    ModelConfig& c = model.config;
    c.name = o.name;
    c.lattice.type = LatticeType::SC18;
    c.lattice.spacing = d;
    const double u_ult = resolve_u_ult(o.material, kBlastUUlt, kBlastSpacing, d);
    c.materials.push_back(make_material(o.material, u_ult));
    MaterialSpec weak = o.material;
    weak.name = "weak_layer";
    weak.youngs_modulus = o.material.youngs_modulus * o.weak_ratio;
    c.materials.push_back(make_material(weak, u_ult));

    const std::array<double, 2> layer = band(g[0], o.weak_x, o.weak_width);
    LatticeSpec spec;
    spec.type = LatticeType::SC18;
    spec.spacing = d;
    for (std::size_t k = 0; k < 3; ++k) {
        spec.box_min[k] = g[k].first;
        spec.box_max[k] = g[k].last();
    }
    spec.holes.push_back(cylinder_region(1, {o.tunnel_x, 0, o.tunnel_z}, r_tunnel));
    spec.materials.push_back(MaterialRegion{
        box_region({layer[0], g[1].lo(), g[2].lo()}, {layer[1], g[1].hi(), g[2].hi()}), 1});
    spec.interfaces.push_back(InterfaceRule{0, 1, 1});
    model.data = build_lattice(spec);

    // Boundaries. The charge band and the rest of the left face split at half-way planes.
    const std::array<double, 2> charge =
        band(g[2], 0.5 * (o.charge_zmin + o.charge_zmax), o.charge_zmax - o.charge_zmin);
    const double x0 = g[0].first;
    const Vec3 left_lo{x0 - 0.5 * d, g[1].lo(), 0};
    BoundaryConfig pulse;
    pulse.name = "charge";
    pulse.type = BoundaryType::Pressure;
    pulse.region =
        box_region({left_lo[0], left_lo[1], charge[0]}, {x0 + 0.5 * d, g[1].hi(), charge[1]});
    pulse.normal = {-1, 0, 0};
    pulse.pressure.t = {0, o.rise, o.pulse_duration};
    pulse.pressure.value = {0, o.peak, 0};
    c.boundaries.push_back(pulse);
    auto viscous = [&](const std::string& name, const Region& region, const Vec3& normal) {
        BoundaryConfig b;
        b.name = name;
        b.type = BoundaryType::Viscous;
        b.region = region;
        b.normal = normal;
        c.boundaries.push_back(b);
    };
    viscous("right", face_region(0, +1), {1, 0, 0});
    viscous("top", face_region(2, +1), {0, 0, 1});
    viscous("bottom", face_region(2, -1), {0, 0, -1});
    if (o.left_viscous) {
        if (charge[0] > g[2].lo())
            viscous("left_lower",
                    box_region({left_lo[0], left_lo[1], g[2].lo()},
                               {x0 + 0.5 * d, g[1].hi(), charge[0]}),
                    {-1, 0, 0});
        if (charge[1] < g[2].hi())
            viscous("left_upper",
                    box_region({left_lo[0], left_lo[1], charge[1]},
                               {x0 + 0.5 * d, g[1].hi(), g[2].hi()}),
                    {-1, 0, 0});
    }
    c.boundaries.push_back(fixed_boundary("front", face_region(1, -1), {false, true, false}));
    c.boundaries.push_back(fixed_boundary("back", face_region(1, +1), {false, true, false}));
    c.output.probes.push_back(ProbeConfig{"ppv", {o.probe_x, ymid, o.probe_z}});
    c.output.probes.push_back(ProbeConfig{"wall", {o.tunnel_x - r_tunnel, ymid, o.tunnel_z}});

    const MaterialConfig& rock = c.materials[0];
    const double nu = rock.poisson_ratio;
    const double cp =
        std::sqrt(rock.youngs_modulus * (1 - nu) / ((1 + nu) * (1 - 2 * nu) * rock.density));
    c.description = "Blast near a tunnel: block " + g4(lx) + " x " + g4(g[1].extent()) + " x " +
                    g4(lz) + " m, SC-18 spacing " + g4(d) + " m, " +
                    std::to_string(model.data.particles.size()) +
                    " particles; tunnel D = " + g4(o.tunnel_diameter) + " m at (" + g4(o.tunnel_x) +
                    ", " + g4(o.tunnel_z) + ") m; weak layer ratio " + g4(o.weak_ratio) +
                    " at x = " + g4(o.weak_x) + " m; triangular pulse " + g4(o.peak) +
                    " Pa, rise " + g4(o.rise) + " s, total " + g4(o.pulse_duration) + " s";
    model.notes.push_back("weak layer: x in [" + g4(layer[0]) + ", " + g4(layer[1]) +
                          "] m, E = " + quantity(c.materials[1].youngs_modulus, "Pa"));
    model.notes.push_back("charge: z in [" + g4(charge[0]) + ", " + g4(charge[1]) +
                          "] m on the left face, peak " + quantity(o.peak, "Pa"));
    model.notes.push_back("P wave c_p = " + quantity(cp, "m/s") + ": reaches the probe 'ppv' at " +
                          quantity(o.probe_x / cp, "s") + ", the tunnel wall at " +
                          quantity((o.tunnel_x - r_tunnel) / cp, "s"));
    apply_run_control(c, o.run, 8e-3);
    finish_model(model);
    return model;
}

} // namespace dlsm::builders
