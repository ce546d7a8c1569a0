// `dlsm model uniaxial-image` (uniaxial_image.hpp).
#include "builders/uniaxial_image.hpp"

#include <algorithm>
#include <cmath>
#include <map>

#include <nlohmann/json.hpp>

#include "dlsm/base/error.hpp"

namespace dlsm::builders {

namespace {

// The slot of the material pair (a, b), a <= b, in an nm × nm table.
std::size_t pair_slot(int a, int b, int nm) {
    return std::size_t(a) * std::size_t(nm) + std::size_t(b);
}

int parse_grey(const std::string& text, const std::string& what) {
    const double v = parse_double(text, what);
    if (v != std::floor(v) || v < 0 || v > 255)
        refuse(what + ": grey level \"" + text + "\" must be an integer in 0..255");
    return static_cast<int>(v);
}

// Checks names and that the grey ranges cover 0..255 exactly once; returns the level → mineral
// table.
std::array<int, 256> grey_table(const std::vector<MineralSpec>& minerals) {
    std::array<int, 256> table;
    table.fill(-1);
    for (std::size_t m = 0; m < minerals.size(); ++m) {
        const MineralSpec& s = minerals[m];
        if (s.name.empty())
            refuse("--minerals entry " + std::to_string(m + 1) + ": the mineral needs a name");
        for (std::size_t j = 0; j < m; ++j) {
            if (minerals[j].name == s.name)
                refuse("--minerals: the name \"" + s.name + "\" is used twice");
        }
        if (s.grey_min < 0 || s.grey_max > 255 || s.grey_min > s.grey_max) {
            refuse("--minerals \"" + s.name + "\": grey range " + std::to_string(s.grey_min) + "-" +
                   std::to_string(s.grey_max) + " must satisfy 0 <= lo <= hi <= 255");
        }
        for (int g = s.grey_min; g <= s.grey_max; ++g) {
            if (table[static_cast<std::size_t>(g)] >= 0) {
                refuse("--minerals: grey level " + std::to_string(g) + " is in both \"" +
                       minerals[static_cast<std::size_t>(table[static_cast<std::size_t>(g)])].name +
                       "\" and \"" + s.name + "\"");
            }
            table[static_cast<std::size_t>(g)] = static_cast<int>(m);
        }
    }
    for (int g = 0; g < 256; ++g) {
        if (table[static_cast<std::size_t>(g)] < 0) {
            refuse("--minerals: grey level " + std::to_string(g) +
                   " belongs to no mineral (the ranges must cover 0-255)");
        }
    }
    return table;
}

} // namespace

std::vector<MineralSpec> default_minerals() {
    MineralSpec dark, light;
    dark.name = "dark";
    dark.grey_min = 0;
    dark.grey_max = 127;
    light.name = "light";
    light.grey_min = 128;
    light.grey_max = 255;
    return {dark, light};
}

std::vector<MineralSpec> parse_minerals(const std::string& text) {
    std::vector<MineralSpec> out;
    for (const std::string& entry : split(text, ',')) {
        const std::string what = "--minerals entry \"" + entry + "\"";
        const std::vector<std::string> f = split(entry, ':');
        if (f.size() < 2 || f.size() > 6) {
            refuse(what + ": expected \"LO-HI:name[:E[:nu[:rho[:u_ult]]]]\"");
        }
        MineralSpec m;
        const std::vector<std::string> range = split(f[0], '-');
        if (range.size() == 1) {
            m.grey_min = m.grey_max = parse_grey(range[0], what);
        } else if (range.size() == 2) {
            m.grey_min = parse_grey(range[0], what);
            m.grey_max = parse_grey(range[1], what);
        } else {
            refuse(what + ": grey range \"" + f[0] + "\" must be LO-HI or a single level");
        }
        m.name = f[1];
        std::optional<double>* targets[4] = {&m.youngs_modulus, &m.poisson_ratio, &m.density,
                                             &m.u_ult};
        static const char* const kNames[4] = {"E", "nu", "rho", "u_ult"};
        for (std::size_t k = 2; k < f.size(); ++k) {
            if (f[k].find_first_not_of(" \t") == std::string::npos)
                continue;
            *targets[k - 2] = parse_double(f[k], what + " " + kNames[k - 2]);
        }
        out.push_back(m);
    }
    grey_table(out);
    return out;
}

std::vector<MineralSpec> parse_minerals_json(const std::string& text, const std::string& file) {
    nlohmann::json j;
    try {
        j = nlohmann::json::parse(text);
    } catch (const nlohmann::json::exception& e) {
        refuse(file + ": malformed JSON: " + e.what());
    }
    if (j.is_object() && j.contains("minerals") && j.size() == 1)
        j = j["minerals"];
    if (!j.is_array() || j.empty())
        refuse(file + ": expected a non-empty array of minerals (or {\"minerals\": [...]})");
    std::vector<MineralSpec> out;
    for (std::size_t k = 0; k < j.size(); ++k) {
        const nlohmann::json& e = j[k];
        const std::string at = file + ": [" + std::to_string(k) + "]";
        if (!e.is_object())
            refuse(at + ": must be an object");
        MineralSpec m;
        for (auto it = e.begin(); it != e.end(); ++it) {
            const std::string& key = it.key();
            const nlohmann::json& v = it.value();
            auto number = [&]() {
                if (!v.is_number())
                    refuse(at + "." + key + ": " + v.dump() + " must be a number");
                return v.get<double>();
            };
            if (key == "name") {
                if (!v.is_string())
                    refuse(at + ".name: must be a string");
                m.name = v.get<std::string>();
            } else if (key == "grey") {
                auto level = [&](const nlohmann::json& g) {
                    if (!g.is_number_integer() || g.get<int>() < 0 || g.get<int>() > 255)
                        refuse(at + ".grey: " + g.dump() + " must be an integer in 0..255");
                    return g.get<int>();
                };
                if (v.is_array() && v.size() == 2) {
                    m.grey_min = level(v[0]);
                    m.grey_max = level(v[1]);
                } else if (!v.is_array()) {
                    m.grey_min = m.grey_max = level(v);
                } else {
                    refuse(at + ".grey: must be [lo, hi] or one level");
                }
            } else if (key == "youngs_modulus") {
                m.youngs_modulus = number();
            } else if (key == "poisson_ratio") {
                m.poisson_ratio = number();
            } else if (key == "density") {
                m.density = number();
            } else if (key == "u_ult") {
                m.u_ult = number();
            } else {
                refuse(at + "." + key +
                       ": unknown key (allowed: grey, name, youngs_modulus, "
                       "poisson_ratio, density, u_ult)");
            }
        }
        if (!e.contains("grey"))
            refuse(at + ".grey: is required");
        out.push_back(m);
    }
    grey_table(out);
    return out;
}

std::array<GridAxis, 3> uniaxial_image_grid(const UniaxialImageOptions& o, int image_width,
                                            int image_height, double d) {
    if (!(std::isfinite(o.width) && o.width > 0))
        refuse("--width " + num(o.width) + ": must be a length > 0 (m)");
    const double height = o.width * image_height / image_width;
    const double thickness = o.thickness.value_or(5 * d);
    if (!(std::isfinite(thickness) && thickness > 0))
        refuse("--thickness " + num(thickness) + ": must be a length > 0 (m)");
    return {centred_axis(0, o.width, d, 2), centred_axis(0, thickness, d, 2),
            centred_axis(0, height, d, 2)};
}

BuiltModel build_uniaxial_image(const UniaxialImageOptions& o) {
    return build_uniaxial_image(o, read_grey_image(o.image));
}

BuiltModel build_uniaxial_image(const UniaxialImageOptions& o, const GreyImage& image) {
    const double d = resolve_spacing(o.resolution, kImageSpacing, [&](double s) {
        const auto g = uniaxial_image_grid(o, image.width, image.height, s);
        return static_cast<double>(g[0].n) * static_cast<double>(g[1].n) *
               static_cast<double>(g[2].n);
    });
    const std::array<GridAxis, 3> g = uniaxial_image_grid(o, image.width, image.height, d);
    const std::vector<MineralSpec> minerals = o.minerals.empty() ? default_minerals() : o.minerals;
    const std::array<int, 256> table = grey_table(minerals);

    BuiltModel model;
    ModelConfig& c = model.config;
    c.name = o.name;
    c.lattice.type = LatticeType::SC18;
    c.lattice.spacing = d;
    const double intra_u = o.u_ult.value_or(kImageUUlt * d / kImageSpacing);
    const double inter_u = o.interface_u_ult.value_or(kImageInterfaceUUlt * d / kImageSpacing);
    if (!(std::isfinite(inter_u) && inter_u > 0))
        refuse("--interface-u-ult " + num(inter_u) + ": must be > 0 (m)");
    for (const MineralSpec& m : minerals) {
        MaterialSpec spec;
        spec.name = m.name;
        spec.youngs_modulus = m.youngs_modulus.value_or(o.youngs_modulus);
        spec.poisson_ratio = m.poisson_ratio.value_or(o.poisson_ratio);
        spec.density = m.density.value_or(o.density);
        spec.law = LawType::Brittle;
        try {
            c.materials.push_back(make_material(spec, m.u_ult.value_or(intra_u)));
        } catch (const Error& e) {
            refuse("mineral \"" + m.name + "\": " + e.what());
        }
    }

    LatticeSpec spec;
    spec.type = LatticeType::SC18;
    spec.spacing = d;
    for (std::size_t k = 0; k < 3; ++k) {
        spec.box_min[k] = g[k].first;
        spec.box_max[k] = g[k].last();
    }
    model.data = build_lattice(spec);

    // Minerals per particle. build_lattice numbers the sites x fastest, then y, then z, and
    // keeps them all here: id = i + n_x (j + n_y k).
    ParticleSet& p = model.data.particles;
    const std::int64_t nx = g[0].n, ny = g[1].n, nz = g[2].n;
    std::vector<std::int64_t> mineral_count(minerals.size(), 0);
    for (std::size_t row = 0; row < p.size(); ++row) {
        const std::int64_t id = p.id[row];
        const std::int64_t i = id % nx, k = id / (nx * ny);
        const auto column = static_cast<int>(
            std::floor((static_cast<double>(i) + 0.5) * image.width / static_cast<double>(nx)));
        const auto image_row = static_cast<int>(std::floor((static_cast<double>(nz - 1 - k) + 0.5) *
                                                           image.height / static_cast<double>(nz)));
        const int m = table[image.at(std::clamp(column, 0, image.width - 1),
                                     std::clamp(image_row, 0, image.height - 1))];
        p.material[row] = m;
        ++mineral_count[static_cast<std::size_t>(m)];
    }
    // Bond materials: the common mineral, or the interface material of the pair.
    const auto nm = static_cast<int>(minerals.size());
    std::vector<int> pair_material(static_cast<std::size_t>(nm * nm), -1);
    BondSet& b = model.data.bonds;
    auto material_of = [&](std::int64_t id) { return p.material[static_cast<std::size_t>(id)]; };
    for (std::size_t k = 0; k < b.size(); ++k) {
        const int ma = material_of(b.pairs[k][0]), mb = material_of(b.pairs[k][1]);
        if (ma != mb)
            pair_material[pair_slot(std::min(ma, mb), std::max(ma, mb), nm)] = 0;
    }
    std::int64_t interface_bonds = 0;
    for (int a = 0; a < nm; ++a) {
        for (int bb = a + 1; bb < nm; ++bb) {
            int& slot = pair_material[pair_slot(a, bb, nm)];
            if (slot < 0)
                continue;
            const MaterialConfig& ma = c.materials[static_cast<std::size_t>(a)];
            const MaterialConfig& mb = c.materials[static_cast<std::size_t>(bb)];
            MaterialConfig inter = ma;
            inter.name = "interface_" + ma.name + "_" + mb.name;
            inter.youngs_modulus =
                2 * ma.youngs_modulus * mb.youngs_modulus / (ma.youngs_modulus + mb.youngs_modulus);
            inter.poisson_ratio = 0.5 * (ma.poisson_ratio + mb.poisson_ratio);
            inter.density = 0.5 * (ma.density + mb.density);
            inter.normal = DamageLaw{};
            inter.normal.type = LawType::Brittle;
            inter.normal.u_ult = inter_u;
            slot = static_cast<int>(c.materials.size());
            c.materials.push_back(inter);
        }
    }
    for (std::size_t k = 0; k < b.size(); ++k) {
        const int ma = material_of(b.pairs[k][0]), mb = material_of(b.pairs[k][1]);
        if (ma == mb) {
            b.material[k] = ma;
        } else {
            b.material[k] = pair_material[pair_slot(std::min(ma, mb), std::max(ma, mb), nm)];
            ++interface_bonds;
        }
    }

    // Platens.
    if (!(std::isfinite(o.platen_velocity) && o.platen_velocity > 0))
        refuse("--velocity " + num(o.platen_velocity) + ": must be > 0 (m/s)");
    if (o.load == UniaxialLoad::None)
        refuse("--load: the image specimen is loaded in tension or compression");
    const bool tension = o.load == UniaxialLoad::Tension;
    const double v = o.platen_velocity;
    const double length = g[2].last() - g[2].first;
    const bool clamped = o.grip == PlatenGrip::Clamped;
    const std::array<bool, 3> comps{clamped, clamped, true};
    for (const int side : {+1, -1}) {
        BoundaryConfig platen = velocity_boundary(side > 0 ? "top" : "bottom", face_region(2, side),
                                                  {0, 0, (tension ? 1 : -1) * side * v}, comps);
        platen.area = g[0].extent() * g[1].extent();
        platen.gauge_length = 0.5 * length;
        c.boundaries.push_back(platen);
    }
    const double strain_rate = 2 * v / length;
    double failure_strain = 0;
    for (const MaterialConfig& m : c.materials)
        failure_strain = std::max(failure_strain, m.normal.u_ult / d);
    const double default_duration = (tension ? 3 : 12) * failure_strain / strain_rate;

    c.description = std::string("Uniaxial ") + (tension ? "tension" : "compression") +
                    " of an image-based specimen (" + o.image.filename().string() + ", " +
                    std::to_string(image.width) + " x " + std::to_string(image.height) + " px) " +
                    g4(g[0].extent()) + " x " + g4(g[1].extent()) + " x " + g4(g[2].extent()) +
                    " m, SC-18 spacing " + g4(d) + " m; platens +-" + g4(v) + " m/s";
    std::string counts;
    for (std::size_t m = 0; m < minerals.size(); ++m) {
        counts += (m ? ", " : "") + minerals[m].name + " " + std::to_string(mineral_count[m]);
    }
    model.notes.push_back("minerals (particles): " + counts + "; interface bonds " +
                          std::to_string(interface_bonds) + " of " + std::to_string(b.size()) +
                          " (u* " + quantity(inter_u, "m") + ", within minerals " +
                          quantity(intra_u, "m") + ")");
    model.notes.push_back(std::string(tension ? "tension" : "compression") + ": platens at " +
                          quantity(v, "m/s") +
                          " each, nominal strain rate 2v/L = " + quantity(strain_rate, "1/s"));
    apply_run_control(c, o.run, default_duration);
    finish_model(model);
    return model;
}

} // namespace dlsm::builders
