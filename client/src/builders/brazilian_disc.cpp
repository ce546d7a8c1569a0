// `dlsm model brazilian-disc` (brazilian_disc.hpp).
#include "builders/brazilian_disc.hpp"

#include <cmath>

namespace dlsm::builders {

namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kSiteTol = 1e-9; // of d: the region tolerance of region_contains

void check_geometry(const BrazilianDiscOptions& o) {
    if (!(std::isfinite(o.diameter) && o.diameter > 0))
        refuse("--diameter " + num(o.diameter) + ": must be a length > 0 (m)");
    if (!(std::isfinite(o.thickness) && o.thickness > 0))
        refuse("--thickness " + num(o.thickness) + ": must be a length > 0 (m)");
}

// Half-width of row k (z = k d) in sites: the row holds 2·half + 1 sites, or none (−1).
std::int64_t row_half_sites(double radius, double d, std::int64_t k) {
    const double r = radius / d + kSiteTol;
    const double z = static_cast<double>(k);
    if (z * z > r * r)
        return -1;
    return static_cast<std::int64_t>(std::floor(std::sqrt(r * r - z * z)));
}

std::int64_t pole_row(double radius, double d) {
    return static_cast<std::int64_t>(std::floor(radius / d + kSiteTol));
}

} // namespace

double brazilian_disc_count(const BrazilianDiscOptions& o, double d) {
    check_geometry(o);
    const double radius = 0.5 * o.diameter;
    const std::int64_t m = pole_row(radius, d);
    double in_plane = 0;
    for (std::int64_t k = -m; k <= m; ++k)
        in_plane += static_cast<double>(2 * row_half_sites(radius, d, k) + 1);
    const GridAxis y = centred_axis(-0.5 * o.thickness, 0.5 * o.thickness, d, 2);
    return in_plane * static_cast<double>(y.n);
}

BuiltModel build_brazilian_disc(const BrazilianDiscOptions& o) {
    check_geometry(o);
    const double d = resolve_spacing(o.resolution, kDiscSpacing,
                                     [&](double s) { return brazilian_disc_count(o, s); });
    const double radius = 0.5 * o.diameter;
    const std::int64_t m = pole_row(radius, d);
    if (m < 2) {
        refuse("spacing " + num(d) + " m: the disc of diameter " + num(o.diameter) +
               " m needs a spacing below D/4 (at least 5 rows)");
    }
    const GridAxis y = centred_axis(-0.5 * o.thickness, 0.5 * o.thickness, d, 2);
    const double thickness = y.extent();

    BuiltModel model;
    ModelConfig& c = model.config;
    c.name = o.name;
    c.lattice.type = LatticeType::SC18;
    c.lattice.spacing = d;
    if (!(std::isfinite(o.tensile_strength) && o.tensile_strength > 0))
        refuse("--tensile-strength " + num(o.tensile_strength) + ": must be > 0 (Pa)");
    const double u_ult =
        o.material.u_ult.value_or(o.tensile_strength * d / o.material.youngs_modulus);
    c.materials.push_back(make_material(o.material, u_ult));

    LatticeSpec spec;
    spec.type = LatticeType::SC18;
    spec.spacing = d;
    const double edge = static_cast<double>(m) * d;
    spec.box_min = {-edge, y.first, -edge};
    spec.box_max = {edge, y.last(), edge};
    spec.keep.push_back(cylinder_region(1, {0, 0, 0}, radius));
    model.data = build_lattice(spec);

    // Platen caps: from the pole row down to the first row at least platen_width wide.
    if (!(std::isfinite(o.platen_width) && o.platen_width > 0 && o.platen_width <= o.diameter))
        refuse("--platen-width " + num(o.platen_width) + ": must be in (0, D = " + num(o.diameter) +
               "] (m)");
    std::int64_t k = m;
    while (k > 0 && static_cast<double>(2 * row_half_sites(radius, d, k) + 1) * d < o.platen_width)
        --k;
    const std::int64_t rows = m - k + 1;
    const double width = static_cast<double>(2 * row_half_sites(radius, d, k) + 1) * d;
    const double depth = (static_cast<double>(rows) - 0.5) * d;
    if (!(std::isfinite(o.platen_velocity) && o.platen_velocity > 0))
        refuse("--platen-velocity " + num(o.platen_velocity) + ": must be > 0 (m/s)");
    const double v = o.platen_velocity;
    const double area = kPi * o.diameter * thickness / 2;
    for (const int side : {+1, -1}) {
        BoundaryConfig b =
            velocity_boundary(side > 0 ? "top" : "bottom", face_region(2, side, depth),
                              {0, 0, -side * v}, {true, false, true});
        b.area = area;
        b.gauge_length = 0.5 * o.diameter;
        c.boundaries.push_back(b);
    }
    c.output.probes.push_back(ProbeConfig{"centre", {0, 0, 0}});

    const double strain_rate = 2 * v / o.diameter;
    const double failure_strain = c.materials[0].normal.type == LawType::Elastic
                                      ? o.tensile_strength / o.material.youngs_modulus
                                      : u_ult / d;
    const double default_duration = 5 * failure_strain / strain_rate;
    c.description =
        "Brazilian disc D = " + g4(o.diameter) + " m, t = " + g4(thickness) + " m, SC-18 spacing " +
        g4(d) + " m, " + std::to_string(model.data.particles.size()) + " particles; platens at " +
        g4(v) + " m/s each (2v/D = " + g4(strain_rate) + " 1/s); top_stress = 2P/(pi D t)";
    model.notes.push_back("platens 'top'/'bottom': " + std::to_string(rows) +
                          " row(s) each, contact width " + quantity(width, "m") + ", " +
                          quantity(v, "m/s") + " towards the centre (nominal strain rate " +
                          quantity(strain_rate, "1/s") + ")");
    model.notes.push_back("history: top_stress = 2P/(pi D t) (indirect tensile stress, area = "
                          "pi D t / 2), top_strain = diametral strain (gauge D/2)");
    apply_run_control(c, o.run, default_duration);
    finish_model(model);
    return model;
}

} // namespace dlsm::builders
