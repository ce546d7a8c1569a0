// `dlsm model box` (box.hpp).
#include "builders/box.hpp"

#include <algorithm>
#include <cmath>

namespace dlsm::builders {

namespace {

constexpr double kSqrt2 = 1.41421356237309504880;
constexpr double kRandomJitter = 0.15; // fraction of d: keeps every face neighbour bonded

std::string material_box_text(std::size_t k) {
    return "--material-box #" + std::to_string(k + 1);
}

} // namespace

MaterialBox parse_material_box(const std::string& text) {
    const std::string what = "--material-box \"" + text + "\"";
    const std::vector<std::string> parts = split(text, ':');
    if (parts.size() > 5) {
        refuse(what + ": expected \"xmin,ymin,zmin,xmax,ymax,zmax[:E[:nu[:rho[:u_ult]]]]\", got " +
               std::to_string(parts.size()) + " ':'-separated fields");
    }
    const std::vector<std::string> corners = split(parts[0], ',');
    if (corners.size() != 6) {
        refuse(what +
               ": the box needs 6 comma-separated coordinates xmin,ymin,zmin,xmax,ymax,zmax"
               " (m), got " +
               std::to_string(corners.size()));
    }
    MaterialBox box;
    static const char* const kNames[6] = {"xmin", "ymin", "zmin", "xmax", "ymax", "zmax"};
    for (std::size_t k = 0; k < 6; ++k) {
        const double v = parse_double(corners[k], what + " " + kNames[k]);
        (k < 3 ? box.min : box.max)[k % 3] = v;
    }
    for (std::size_t k = 0; k < 3; ++k) {
        if (box.max[k] < box.min[k]) {
            refuse(what + ": " + kNames[k + 3] + " = " + num(box.max[k]) + " is below " +
                   kNames[k] + " = " + num(box.min[k]));
        }
    }
    static const char* const kFields[5] = {"", "E", "nu", "rho", "u_ult"};
    std::optional<double>* targets[5] = {nullptr, &box.youngs_modulus, &box.poisson_ratio,
                                         &box.density, &box.u_ult};
    for (std::size_t k = 1; k < parts.size(); ++k) {
        if (parts[k].find_first_not_of(" \t") == std::string::npos)
            continue; // empty: the base material's value
        *targets[k] = parse_double(parts[k], what + " " + kFields[k]);
    }
    return box;
}

double grid_step(LatticeType type, double spacing) {
    return type == LatticeType::FCC12 ? spacing / kSqrt2 : spacing;
}

std::array<GridAxis, 3> box_grid(const BoxOptions& o, double spacing) {
    const double h = grid_step(o.lattice, spacing);
    std::array<GridAxis, 3> axes;
    for (std::size_t k = 0; k < 3; ++k) {
        if (o.cells) {
            const std::int64_t n = (*o.cells)[k];
            if (n < 2) {
                refuse("--cells " + std::to_string(n) + " along " + "xyz"[k] +
                       ": needs at least 2 lattice planes (one plane has no 3D strain)");
            }
            axes[k] = GridAxis{n, 0.5 * h, h};
        } else {
            if (!(std::isfinite(o.size[k]) && o.size[k] > 0)) {
                refuse(std::string("--size ") + "xyz"[k] + " = " + num(o.size[k]) +
                       ": must be a length > 0 (m)");
            }
            axes[k] = centred_axis(0, o.size[k], h, 2);
        }
    }
    return axes;
}

BuiltModel build_box(const BoxOptions& o) {
    if (o.cells && o.resolution.particles)
        refuse("--particles and --cells: the cells fix the particle count; give one of them");
    const double d = resolve_spacing(o.resolution, kBoxSpacing, [&](double s) {
        const auto g = box_grid(o, s);
        const double n =
            static_cast<double>(g[0].n) * static_cast<double>(g[1].n) * static_cast<double>(g[2].n);
        return o.lattice == LatticeType::FCC12 ? 0.5 * n : n;
    });
    const std::array<GridAxis, 3> g = box_grid(o, d);

    BuiltModel model;
    ModelConfig& c = model.config;
    c.name = o.name;
    c.lattice.type = o.lattice;
    c.lattice.spacing = d;
    if (o.lattice == LatticeType::Random)
        c.lattice.cutoff = 1.5 * d;

    // Materials: the base, then one per material box.
    if (!(std::isfinite(o.tensile_strength) && o.tensile_strength > 0))
        refuse("--tensile-strength " + num(o.tensile_strength) + ": must be > 0 (Pa)");
    const double base_u =
        o.material.u_ult.value_or(o.tensile_strength * d / o.material.youngs_modulus);
    c.materials.push_back(make_material(o.material, base_u));
    LatticeSpec spec;
    spec.type = o.lattice;
    spec.spacing = d;
    spec.jitter = kRandomJitter;
    spec.seed = o.seed;
    for (std::size_t k = 0; k < 3; ++k) {
        spec.box_min[k] = g[k].first;
        spec.box_max[k] = g[k].last();
    }
    for (std::size_t k = 0; k < o.material_boxes.size(); ++k) {
        const MaterialBox& b = o.material_boxes[k];
        MaterialSpec m = o.material;
        m.name = "box" + std::to_string(k + 1);
        m.youngs_modulus = b.youngs_modulus.value_or(m.youngs_modulus);
        m.poisson_ratio = b.poisson_ratio.value_or(m.poisson_ratio);
        m.density = b.density.value_or(m.density);
        try {
            c.materials.push_back(make_material(m, b.u_ult.value_or(base_u)));
        } catch (const Error& e) {
            refuse(material_box_text(k) + ": " + e.what());
        }
        spec.materials.push_back(MaterialRegion{box_region(b.min, b.max), static_cast<int>(k + 1)});
        for (std::size_t j = 0; j <= k; ++j) {
            spec.interfaces.push_back(InterfaceRule{static_cast<int>(j), static_cast<int>(k + 1),
                                                    static_cast<int>(k + 1)});
        }
    }
    model.data = build_lattice(spec);
    for (std::size_t k = 0; k < o.material_boxes.size(); ++k) {
        const auto id = static_cast<std::int32_t>(k + 1);
        const auto& mat = model.data.particles.material;
        if (std::find(mat.begin(), mat.end(), id) == mat.end()) {
            refuse(material_box_text(k) + " selects no particle (the block spans [0, " +
                   num(g[0].extent()) + "] x [0, " + num(g[1].extent()) + "] x [0, " +
                   num(g[2].extent()) + "] m; later boxes override earlier ones)");
        }
    }

    // Load.
    const double length = g[2].last() - g[2].first; // m: between the platen layers
    const double area = g[0].extent() * g[1].extent();
    // Face depth: one lattice plane (random packings: the jittered top layer).
    const std::optional<double> depth =
        o.lattice == LatticeType::Random ? std::optional<double>(0.6 * d) : std::nullopt;
    // Estimate: the largest over the materials of the bar's strain at which its most stretched
    // bond reaches u*: u*/d over that bond's n·ε̂·n for the uniaxial ε̂ = diag(−ν, −ν, 1) —
    // 1 for the axial bonds of SC-18 and a random packing; (1 − ν)/2 for FCC-12, whose bonds
    // are all at 45° or 90° to the axis (with the bare u*/d its default bar broke no bond).
    double failure_strain = 0;
    for (const MaterialConfig& m : c.materials) {
        const double along_bond = o.lattice == LatticeType::FCC12 ? (1 - m.poisson_ratio) / 2 : 1.0;
        failure_strain = std::max(failure_strain, m.normal.type == LawType::Elastic
                                                      ? o.tensile_strength / m.youngs_modulus
                                                      : m.normal.u_ult / d / along_bond);
    }
    double default_duration = 0;
    if (o.load == UniaxialLoad::None) {
        const double cp = std::sqrt(o.material.youngs_modulus / o.material.density);
        const double longest = std::max({g[0].extent(), g[1].extent(), g[2].extent()});
        default_duration = 20 * longest / cp;
    } else {
        if (!(std::isfinite(o.strain_rate) && o.strain_rate > 0))
            refuse("--strain-rate " + num(o.strain_rate) + ": must be > 0 (1/s)");
        const bool tension = o.load == UniaxialLoad::Tension;
        const double v = (tension ? 1 : -1) * o.strain_rate * length;
        const bool clamped = o.grip == PlatenGrip::Clamped;
        const std::array<bool, 3> comps{clamped, clamped, true};
        BoundaryConfig top = velocity_boundary("top", face_region(2, +1, depth), {0, 0, v}, comps);
        top.area = area;
        top.gauge_length = length;
        c.boundaries.push_back(top);
        c.boundaries.push_back(fixed_boundary("bottom", face_region(2, -1, depth), comps));
        default_duration = (tension ? 2 : 12) * failure_strain / o.strain_rate;
        model.notes.push_back(
            std::string(tension ? "tension" : "compression") + ": platen 'top' at " +
            quantity(v, "m/s") + " (strain rate " + quantity(o.strain_rate, "1/s") + " over " +
            quantity(length, "m") + "), 'bottom' held in z; failure strain estimate " +
            std::string(o.lattice == LatticeType::FCC12 ? "u*/d / ((1 - nu)/2)" : "u*/d") + " = " +
            g4(failure_strain) + ", reached at " + quantity(failure_strain / o.strain_rate, "s"));
    }
    c.description = "Box " + g4(g[0].extent()) + " x " + g4(g[1].extent()) + " x " +
                    g4(g[2].extent()) + " m, " + to_string(o.lattice) + " spacing " + g4(d) + " m" +
                    (o.load == UniaxialLoad::None
                         ? std::string(", no load")
                         : std::string(o.load == UniaxialLoad::Tension ? ", uniaxial tension"
                                                                       : ", uniaxial compression") +
                               " at " + g4(o.strain_rate) + " 1/s");
    apply_run_control(c, o.run, default_duration);
    finish_model(model);
    return model;
}

} // namespace dlsm::builders
