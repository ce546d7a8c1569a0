// `dlsm model tbm-cutter` (tbm_cutter.hpp).
#include "builders/tbm_cutter.hpp"

#include <cmath>

namespace dlsm::builders {

std::array<GridAxis, 3> tbm_cutter_grid(const TbmCutterOptions& o, double d) {
    return block_grid(o.size, d);
}

BuiltModel build_tbm_cutter(const TbmCutterOptions& o) {
    const double d = resolve_spacing(o.resolution, kTbmSpacing, [&](double s) {
        const auto g = tbm_cutter_grid(o, s);
        return static_cast<double>(g[0].n) * static_cast<double>(g[1].n) *
               static_cast<double>(g[2].n);
    });
    const std::array<GridAxis, 3> g = tbm_cutter_grid(o, d);

    BuiltModel model;
    ModelConfig& c = model.config;
    c.name = o.name;
    c.lattice.type = LatticeType::SC18;
    c.lattice.spacing = d;
    const double u_ult = resolve_u_ult(o.material, kTbmUUlt, kTbmSpacing, d);
    c.materials.push_back(make_material(o.material, u_ult));

    LatticeSpec spec;
    spec.type = LatticeType::SC18;
    spec.spacing = d;
    for (std::size_t k = 0; k < 3; ++k) {
        spec.box_min[k] = g[k].first;
        spec.box_max[k] = g[k].last();
    }
    model.data = build_lattice(spec);

    if (!(std::isfinite(o.cutter_width) && o.cutter_width > 0 && o.cutter_width <= g[0].extent()))
        refuse("--cutter-width " + num(o.cutter_width) + ": must be in (0, " + num(g[0].extent()) +
               "] m (the slab width)");
    if (!(std::isfinite(o.cutter_velocity) && o.cutter_velocity > 0))
        refuse("--cutter-velocity " + num(o.cutter_velocity) + ": must be > 0 (m/s)");
    if (!(std::isfinite(o.load_time) && o.load_time > 0))
        refuse("--load-time " + num(o.load_time) + ": must be > 0 (s)");
    const std::array<double, 2> strip = band(g[0], 0.5 * g[0].extent(), o.cutter_width);
    const double top = g[2].last();
    BoundaryConfig cutter = velocity_boundary(
        "cutter",
        box_region({strip[0], g[1].lo(), top - 0.5 * d}, {strip[1], g[1].hi(), top + 0.5 * d}),
        {0, 0, -o.cutter_velocity}, {true, true, true});
    cutter.end = o.load_time;
    cutter.after = AfterEnd::Hold;
    cutter.area = (strip[1] - strip[0]) * g[1].extent();
    c.boundaries.push_back(cutter);
    c.boundaries.push_back(fixed_boundary("left", face_region(0, -1), {true, false, false}));
    c.boundaries.push_back(fixed_boundary("right", face_region(0, +1), {true, false, false}));
    c.boundaries.push_back(fixed_boundary("base", face_region(2, -1), {false, false, true}));
    if (o.fix_y_faces) {
        c.boundaries.push_back(fixed_boundary("front", face_region(1, -1), {false, true, false}));
        c.boundaries.push_back(fixed_boundary("back", face_region(1, +1), {false, true, false}));
    }
    c.output.probes.push_back(
        ProbeConfig{"below_cutter", {0.5 * g[0].extent(), 0.5 * g[1].extent(), top - 10 * d}});

    c.description = "TBM cutter slab " + g4(g[0].extent()) + " x " + g4(g[1].extent()) + " x " +
                    g4(g[2].extent()) + " m, SC-18 spacing " + g4(d) + " m, " +
                    std::to_string(model.data.particles.size()) + " particles; cutter " +
                    g4(strip[1] - strip[0]) + " m wide at " + g4(o.cutter_velocity) + " m/s for " +
                    g4(o.load_time) + " s";
    model.notes.push_back("cutter strip: " + quantity(strip[1] - strip[0], "m") + " wide (" +
                          std::to_string(std::llround((strip[1] - strip[0]) / d)) + " columns), " +
                          quantity(o.cutter_velocity, "m/s") + " down until " +
                          quantity(o.load_time, "s") + ", then held (travel " +
                          quantity(o.cutter_velocity * o.load_time, "m") + ")");
    model.notes.push_back(
        "u* = " + quantity(u_ult, "m") + " (tensile strength E u*/d = " +
        quantity(o.material.youngs_modulus * u_ult / d / 1e6, "MPa") +
        "; the paper's printed 1.3e-4 m at 1 mm would be " +
        quantity(o.material.youngs_modulus * kTbmPaperUUlt / kTbmSpacing / 1e9, "GPa") + ")");
    apply_run_control(c, o.run, 0.01, kTbmDt * d / kTbmSpacing);
    finish_model(model);
    return model;
}

} // namespace dlsm::builders
