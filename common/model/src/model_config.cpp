// model.json: parsing and validation, the canonical JSON form, and the step count.
// The schema and every message's format are documented in docs/FORMATS.md ("model.json").
#include "dlsm/model/model_config.hpp"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <fstream>
#include <map>
#include <system_error>
#include <utility>

#include <nlohmann/json.hpp>

#include "config_reader.hpp"
#include "dlsm/base/error.hpp"

namespace dlsm {

namespace {

using config::Choice;
using config::ObjectReader;
using config::Range;
using config::show;
using nlohmann::json;

constexpr std::string_view kFormatName = "dlsm-model";
constexpr std::size_t kMaxModelNameChars = 128;
constexpr std::size_t kMaxLabelChars = 64;

// Tables of the names written in model.json: the enumerations listed in model_config.hpp,
// named by their to_string() (bottom of this file).
template <class E, std::size_t N> std::array<Choice<E>, N> by_name(const std::array<E, N>& values) {
    return [&]<std::size_t... I>(std::index_sequence<I...>) {
        return std::array<Choice<E>, N>{Choice<E>{to_string(values[I]), values[I]}...};
    }
    (std::make_index_sequence<N>());
}

const auto kLatticeTypeNames = by_name(kLatticeTypes);
const auto kLawTypeNames = by_name(kLawTypes);
const auto kShapeNames = by_name(kRegionShapes);
const auto kBoundaryTypeNames = by_name(kBoundaryTypes);
const auto kShearFormNames = by_name(kShearForms);
const auto kDampingTypeNames = by_name(kDampingTypes);
const auto kFieldNames = by_name(kFields);

constexpr std::array kAfterEnd{Choice<AfterEnd>{"free", AfterEnd::Free},
                               Choice<AfterEnd>{"hold", AfterEnd::Hold}};
constexpr std::array kAxes{Choice<int>{"x", 0}, Choice<int>{"y", 1}, Choice<int>{"z", 2}};
// Faces by code 2 × axis + (side > 0).
constexpr std::array kFaces{Choice<int>{"x-", 0}, Choice<int>{"x+", 1}, Choice<int>{"y-", 2},
                            Choice<int>{"y+", 3}, Choice<int>{"z-", 4}, Choice<int>{"z+", 5}};

enum class HistoryForm { Triangular, Table, Constant };
constexpr std::array kHistoryForms{Choice<HistoryForm>{"triangular", HistoryForm::Triangular},
                                   Choice<HistoryForm>{"table", HistoryForm::Table},
                                   Choice<HistoryForm>{"constant", HistoryForm::Constant}};

// "a pressure", "an elastic".
std::string with_article(std::string_view word) {
    const bool vowel = !word.empty() && std::string_view("aeiou").find(word[0]) != word.npos;
    return (vowel ? "an " : "a ") + std::string(word);
}

// Names that must be unique within one namespace (material names; boundary and probe names,
// which both name history columns).
class NameRegistry {
public:
    explicit NameRegistry(std::string rule) : rule_(std::move(rule)) {}

    // Records the name of the object `r`; refuses a name already recorded.
    void claim(const ObjectReader& r, const std::string& name) {
        const auto [it, inserted] = owner_.emplace(name, r.path());
        if (!inserted) {
            r.fail("name", show(json(name)) + " is already used by " + it->second + ": " + rule_);
        }
    }

private:
    std::string rule_;
    std::map<std::string, std::string> owner_; // name → path of the object using it
};

// A string of 1 to `max_chars` ASCII letters, digits and characters of `punctuation`.
std::string read_identifier(const ObjectReader& r, std::string_view key, std::size_t max_chars,
                            std::string_view punctuation) {
    std::string s = r.string(key);
    const auto allowed = [&](char c) {
        return (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') ||
               punctuation.find(c) != punctuation.npos;
    };
    if (s.empty() || s.size() > max_chars || !std::all_of(s.begin(), s.end(), allowed)) {
        std::string chars = "A-Z a-z 0-9";
        for (char c : punctuation)
            chars += std::string(" ") + c;
        r.fail(key, show(r.required(key)) + " is not allowed: must be 1 to " +
                        std::to_string(max_chars) + " characters from " + chars);
    }
    return s;
}

template <class T, class Parse>
std::vector<T> parse_list(const json& array, const std::string& path, Parse parse) {
    std::vector<T> items;
    items.reserve(array.size());
    for (std::size_t i = 0; i < array.size(); ++i) {
        items.push_back(parse(ObjectReader(array[i], config::index(path, i))));
    }
    return items;
}

// ---------------------------------------------------------------------------------------------
LatticeConfig parse_lattice(const ObjectReader& r) {
    static const std::vector<std::string_view> kKeys{"type", "spacing", "cutoff"};
    LatticeConfig lattice;
    lattice.type = r.choice_or("type", LatticeType::SC18, kLatticeTypeNames);
    const bool random = lattice.type == LatticeType::Random;
    r.allow(random ? kKeys : std::vector<std::string_view>{"type", "spacing"}, kKeys,
            "a lattice of type \"" + std::string(to_string(lattice.type)) + "\"");
    lattice.spacing = r.number("spacing", Range::above(0), "m");
    if (random)
        lattice.cutoff = r.number("cutoff", Range::above(lattice.spacing, "spacing"), "m");
    return lattice;
}

DomainConfig parse_domain(const ObjectReader& r) {
    r.allow({"periodic", "box_min", "box_max", "macro_strain"});
    DomainConfig domain;
    if (const json* periodic = r.optional("periodic")) {
        const std::vector<bool> p = config::read_bools(*periodic, r.path_of("periodic"), 3);
        std::copy(p.begin(), p.end(), domain.periodic.begin());
    }
    const bool any_periodic = domain.periodic[0] || domain.periodic[1] || domain.periodic[2];
    domain.box_min = r.optional_vec3("box_min", "m");
    domain.box_max = r.optional_vec3("box_max", "m");
    if (any_periodic) {
        for (std::string_view key : {"box_min", "box_max"}) {
            if (!r.has(key))
                r.fail(key, "is required when a direction is periodic");
        }
        for (std::size_t k = 0; k < 3; ++k) {
            if (!domain.periodic[k])
                continue;
            const std::string lower = "box_min[" + std::to_string(k) + "]";
            config::read_number(r.required("box_max")[k], config::index(r.path_of("box_max"), k),
                                Range::above((*domain.box_min)[k], lower), "m");
        }
    } else if (domain.box_min.has_value() != domain.box_max.has_value()) {
        r.fail(domain.box_min ? "box_max" : "box_min",
               std::string("is required together with ") +
                   (domain.box_min ? "box_min" : "box_max"));
    }
    if (const json* strain = r.optional("macro_strain")) {
        if (!any_periodic) {
            r.fail("macro_strain", "is only allowed when some direction is periodic");
        }
        const std::vector<double> e =
            config::read_numbers(*strain, r.path_of("macro_strain"), 6, "");
        std::copy(e.begin(), e.end(), domain.macro_strain.begin());
    }
    return domain;
}

// A law object; `shear` for "shear_law", which may not be elastic.
DamageLaw parse_law(const ObjectReader& r, bool shear) {
    static const std::vector<std::string_view> kKeys{"type",   "u_ult", "delta1",
                                                     "delta2", "k_red", "beta"};
    // Number of leading kKeys each law type takes, in LawType order.
    static constexpr std::array<std::size_t, 5> kKeyCount{1, 2, 3, 5, 6};
    DamageLaw law;
    law.type = r.choice("type", kLawTypeNames);
    if (shear && law.type == LawType::Elastic) {
        const auto names = config::names_of(kLawTypeNames);
        r.fail("type", show(r.required("type")) +
                           " is not allowed for a shear law: must be one of " +
                           config::quoted_list(std::span(names).subspan(1)) +
                           " (without shear_law the shear spring follows the normal spring's "
                           "damage)");
    }
    const std::size_t key_count = kKeyCount[static_cast<std::size_t>(law.type)];
    r.allow({kKeys.begin(), kKeys.begin() + static_cast<std::ptrdiff_t>(key_count)}, kKeys,
            with_article(to_string(law.type)) + " law");
    if (law.type == LawType::Elastic)
        return law;

    law.u_ult = r.number("u_ult", Range::above(0), "m");
    law.delta1 = 1; // brittle: linear to u*, then broken
    law.delta2 = 1;
    law.k_red = 0;
    if (law.type >= LawType::Bilinear)
        law.delta1 = r.number("delta1", Range::open(0, 1), "");
    if (law.type >= LawType::Trilinear) {
        law.delta2 = r.number("delta2", Range::open(law.delta1, 1, "delta1"), "");
        law.k_red = r.number("k_red", Range::closed(0, 1), "");
    }
    if (law.type == LawType::Nonlinear) {
        law.beta = r.number_or("beta", DamageLaw{}.beta, Range::open_closed(0, 1), "");
    }
    return law;
}

// The Poisson's ratio limit that depends on whether the material's bonds can break.
void check_poisson_ratio(const ObjectReader& r, const MaterialConfig& m) {
    std::string breakable; // the law that lets bonds break, as written
    if (m.normal.type != LawType::Elastic) {
        breakable = "law \"" + std::string(to_string(m.normal.type)) + "\"";
    } else if (m.shear) {
        breakable = "shear_law \"" + std::string(to_string(m.shear->type)) + "\"";
    }
    const std::string written = show(r.required("poisson_ratio"));
    const std::string negative_shear = "Above 1/4 the shear spring stiffness "
                                       "k_s = 3E(1-4nu)/(alpha(1+nu)(1-2nu)) is negative";
    const std::string reference = "(docs/PHYSICS.md, \"Supported Poisson's ratios\")";
    const std::string breakable_max = show(kMaxPoissonBreakable);
    const std::string elastic_max = show(kMaxPoissonElastic);
    if (!breakable.empty() && m.poisson_ratio > kMaxPoissonBreakable) {
        r.fail(
            "poisson_ratio",
            written + " is not supported for a material whose bonds can break (" + breakable +
                "): allowed -1 < nu <= " + breakable_max + ". " + negative_shear +
                ", and a lattice with broken bonds or irregular surfaces is then unstable " +
                reference + "." +
                (kMaxPoissonElastic > kMaxPoissonBreakable
                     ? " Use an elastic law for " + breakable_max + " < nu <= " + elastic_max + "."
                     : std::string()));
    }
    // (kMaxPoissonElastic: model_config.hpp says why it is 1/4 too)
    if (breakable.empty() && m.poisson_ratio > kMaxPoissonElastic) {
        r.fail("poisson_ratio",
               written + " is not supported for an elastic material: allowed -1 < nu <= " +
                   elastic_max + ". " + negative_shear +
                   ", and then a particle with an incomplete bond shell (a free surface, a hole) "
                   "can move against it: a block with 10 % of its particles removed diverges at "
                   "nu = 0.26 " +
                   reference + ".");
    }
}

MaterialConfig parse_material(const ObjectReader& r, NameRegistry& names) {
    r.allow({"name", "youngs_modulus", "poisson_ratio", "density", "law", "shear_law", "friction"});
    MaterialConfig m;
    m.name = r.string("name");
    if (m.name.empty())
        r.fail("name", "\"\" is not allowed: must be a non-empty string");
    names.claim(r, m.name);
    m.youngs_modulus = r.number("youngs_modulus", Range::above(0), "Pa");
    m.poisson_ratio = r.number("poisson_ratio", Range::open(-1, 0.5), "");
    m.density = r.number("density", Range::above(0), "kg/m^3");
    if (const auto law = r.optional_object("law"))
        m.normal = parse_law(*law, false);
    if (const auto law = r.optional_object("shear_law"))
        m.shear = parse_law(*law, true);
    check_poisson_ratio(r, m);
    m.friction = r.number_or("friction", 0, Range::at_least(0), "");
    return m;
}

// ---------------------------------------------------------------------------------------------
Region parse_region(const ObjectReader& r) {
    static const std::vector<std::string_view> kKeys{"shape", "min",    "max",  "center",
                                                     "axis",  "radius", "face", "depth"};
    Region g;
    g.shape = r.choice("shape", kShapeNames);
    const std::string variant = "a region of shape \"" + std::string(to_string(g.shape)) + "\"";
    switch (g.shape) {
    case RegionShape::All:
        r.allow({"shape"}, kKeys, variant);
        break;
    case RegionShape::Box:
        r.allow({"shape", "min", "max"}, kKeys, variant);
        g.min = r.vec3("min", "m");
        g.max = r.vec3("max", "m");
        for (std::size_t k = 0; k < 3; ++k) {
            config::read_number(r.required("max")[k], config::index(r.path_of("max"), k),
                                Range::at_least(g.min[k], "min[" + std::to_string(k) + "]"), "m");
        }
        break;
    case RegionShape::Cylinder:
        r.allow({"shape", "center", "axis", "radius", "min", "max"}, kKeys, variant);
        g.center = r.vec3("center", "m");
        g.axis = r.choice("axis", kAxes);
        g.radius = r.number("radius", Range::above(0), "m");
        g.axis_min = r.number_or("min", -kInfinity, Range{}, "m");
        g.axis_max = r.number_or("max", kInfinity, Range::above(g.axis_min, "min"), "m");
        break;
    case RegionShape::Sphere:
        r.allow({"shape", "center", "radius"}, kKeys, variant);
        g.center = r.vec3("center", "m");
        g.radius = r.number("radius", Range::above(0), "m");
        break;
    case RegionShape::Face: {
        r.allow({"shape", "face", "depth"}, kKeys, variant);
        const int face = r.choice("face", kFaces);
        g.axis = face / 2;
        g.side = face % 2 == 1 ? 1 : -1;
        g.depth = r.optional_number("depth", Range::above(0), "m");
        break;
    }
    }
    return g;
}

// A history object, stored as a table.
TimeHistory parse_history(const ObjectReader& r) {
    static const std::vector<std::string_view> kKeys{"type",     "peak", "rise",
                                                     "duration", "t",    "value"};
    const HistoryForm form = r.choice("type", kHistoryForms);
    const std::string variant = with_article(config::name_of(kHistoryForms, form)) + " history";
    TimeHistory h;
    switch (form) {
    case HistoryForm::Triangular: {
        r.allow({"type", "peak", "rise", "duration"}, kKeys, variant);
        const double peak = r.number("peak", Range{}, "Pa");
        const double rise = r.number("rise", Range::above(0), "s");
        const double duration = r.number("duration", Range::above(rise, "rise"), "s");
        h.t = {0, rise, duration};
        h.value = {0, peak, 0};
        break;
    }
    case HistoryForm::Table: {
        r.allow({"type", "t", "value"}, kKeys, variant);
        const json& t = r.required("t");
        h.t = config::read_numbers(t, r.path_of("t"), 0, "s");
        for (std::size_t k = 1; k < h.t.size(); ++k) {
            const std::string previous = "t[" + std::to_string(k - 1) + "]";
            config::read_number(t[k], config::index(r.path_of("t"), k),
                                Range::above(h.t[k - 1], previous), "s");
        }
        const json& value = r.required("value");
        h.value = config::read_numbers(value, r.path_of("value"), 0, "Pa");
        if (h.value.size() != h.t.size()) {
            r.fail("value", show(value) + " has " + std::to_string(h.value.size()) +
                                " entries: must have as many as \"t\" (" +
                                std::to_string(h.t.size()) + ")");
        }
        break;
    }
    case HistoryForm::Constant:
        r.allow({"type", "value"}, kKeys, variant);
        h.t = {0};
        h.value = {r.number("value", Range{}, "Pa")};
        break;
    }
    return h;
}

std::array<bool, 3> parse_components(const ObjectReader& r) {
    const json* v = r.optional("components");
    if (v == nullptr)
        return {true, true, true};
    std::array<bool, 3> components{false, false, false};
    for (int axis : config::read_choice_list(*v, r.path_of("components"), kAxes)) {
        components[static_cast<std::size_t>(axis)] = true;
    }
    return components;
}

// A non-zero direction, stored with unit length. A vector already of unit length to rounding
// is kept bit for bit, so that the canonical form reads back unchanged.
Vec3 parse_normal(const ObjectReader& r) {
    Vec3 n = r.vec3("normal", "");
    const double length = std::hypot(n[0], n[1], n[2]);
    if (length == 0) {
        r.fail("normal", show(r.required("normal")) + " is not allowed: must be non-zero");
    }
    if (std::abs(length - 1) > 1e-14) {
        for (double& x : n)
            x /= length;
    }
    return n;
}

std::vector<std::string_view> boundary_keys(BoundaryType type) {
    switch (type) {
    case BoundaryType::Fixed:
        return {"name", "type", "region", "components"};
    case BoundaryType::Velocity:
        return {"name",  "type", "region", "velocity", "components",
                "start", "end",  "after",  "area",     "gauge_length"};
    case BoundaryType::Pressure:
        return {"name", "type", "region", "normal", "history", "area_per_particle"};
    case BoundaryType::Viscous:
        return {"name", "type", "region", "normal", "area_per_particle"};
    }
    return {};
}

// Keys of every boundary type, for "not a parameter of a <type> boundary".
std::vector<std::string_view> all_boundary_keys() {
    std::vector<std::string_view> keys;
    for (const Choice<BoundaryType>& type : kBoundaryTypeNames) {
        for (std::string_view key : boundary_keys(type.value)) {
            if (std::find(keys.begin(), keys.end(), key) == keys.end())
                keys.push_back(key);
        }
    }
    return keys;
}

BoundaryConfig parse_boundary(const ObjectReader& r, NameRegistry& labels) {
    static const std::vector<std::string_view> kKeys = all_boundary_keys();
    BoundaryConfig b;
    b.name = read_identifier(r, "name", kMaxLabelChars, "_-");
    labels.claim(r, b.name);
    b.type = r.choice("type", kBoundaryTypeNames);
    r.allow(boundary_keys(b.type), kKeys, with_article(to_string(b.type)) + " boundary");
    b.region = parse_region(r.object("region"));
    switch (b.type) {
    case BoundaryType::Fixed:
        b.components = parse_components(r);
        break;
    case BoundaryType::Velocity:
        b.velocity = r.vec3("velocity", "m/s");
        b.components = parse_components(r);
        b.start = r.number_or("start", 0, Range::at_least(0), "s");
        b.end = r.number_or("end", kInfinity, Range::above(b.start, "start"), "s");
        b.after = r.choice_or("after", AfterEnd::Free, kAfterEnd);
        b.area = r.optional_number("area", Range::above(0), "m^2");
        b.gauge_length = r.optional_number("gauge_length", Range::above(0), "m");
        break;
    case BoundaryType::Pressure:
        b.normal = parse_normal(r);
        b.pressure = parse_history(r.object("history"));
        b.area_per_particle = r.optional_number("area_per_particle", Range::above(0), "m^2");
        break;
    case BoundaryType::Viscous:
        b.normal = parse_normal(r);
        b.area_per_particle = r.optional_number("area_per_particle", Range::above(0), "m^2");
        break;
    }
    return b;
}

InitialCondition parse_initial(const ObjectReader& r) {
    r.allow({"region", "velocity", "displacement"});
    InitialCondition ic;
    ic.region = parse_region(r.object("region"));
    ic.velocity = r.vec3_or("velocity", {}, "m/s");
    ic.displacement = r.vec3_or("displacement", {}, "m");
    return ic;
}

// ---------------------------------------------------------------------------------------------
void parse_damping(const ObjectReader& r, SolverConfig& s) {
    static const std::vector<std::string_view> kKeys{"type", "alpha", "c"};
    s.damping = r.choice_or("type", DampingType::None, kDampingTypeNames);
    const std::string variant = "damping of type \"" + std::string(to_string(s.damping)) + "\"";
    switch (s.damping) {
    case DampingType::None:
        r.allow({"type"}, kKeys, variant);
        break;
    case DampingType::Local:
        r.allow({"type", "alpha"}, kKeys, variant);
        s.damping_alpha = r.number_or("alpha", s.damping_alpha, Range::closed_open(0, 1), "");
        break;
    case DampingType::Viscous:
        r.allow({"type", "c"}, kKeys, variant);
        s.damping_c = r.number("c", Range::at_least(0), "1/s");
        break;
    }
}

SolverConfig parse_solver(const ObjectReader& r) {
    r.allow({"dt", "dt_safety", "steps", "duration", "shear_formulation", "damping", "contacts",
             "new_contacts", "contact_interval", "gravity"});
    SolverConfig s;
    s.dt = r.optional_number("dt", Range::above(0), "s");
    s.dt_safety = r.number_or("dt_safety", s.dt_safety, Range::open(0, 1), "");
    if (r.has("steps") == r.has("duration")) {
        config::fail(r.path(),
                     std::string("exactly one of \"steps\" and \"duration\" is required (") +
                         (r.has("steps") ? "both are given)" : "neither is given)"));
    }
    if (r.has("steps")) {
        s.steps = r.integer("steps", 1);
    } else {
        s.duration = r.number("duration", Range::above(0), "s");
    }
    s.shear = r.choice_or("shear_formulation", s.shear, kShearFormNames);
    if (const auto damping = r.optional_object("damping"))
        parse_damping(*damping, s);
    s.contacts = r.boolean_or("contacts", s.contacts);
    s.new_contacts = r.boolean_or("new_contacts", s.new_contacts);
    s.contact_interval = r.integer_or("contact_interval", s.contact_interval, 1);
    s.gravity = r.vec3_or("gravity", s.gravity, "m/s^2");
    return s;
}

ProbeConfig parse_probe(const ObjectReader& r, NameRegistry& labels) {
    r.allow({"name", "position"});
    ProbeConfig probe;
    probe.name = read_identifier(r, "name", kMaxLabelChars, "_-");
    labels.claim(r, probe.name);
    probe.position = r.vec3("position", "m");
    return probe;
}

OutputConfig parse_output(const ObjectReader& r, NameRegistry& labels) {
    r.allow({"frame_interval", "fields", "history_interval", "progress_interval",
             "checkpoint_interval", "probes"});
    OutputConfig o;
    o.frame_interval = r.integer_or("frame_interval", o.frame_interval, 0);
    if (const json* fields = r.optional("fields")) {
        o.fields = config::read_choice_list(*fields, r.path_of("fields"), kFieldNames);
    }
    o.history_interval = r.integer_or("history_interval", o.history_interval, 1);
    o.progress_interval = r.integer_or("progress_interval", o.progress_interval, 1);
    o.checkpoint_interval = r.integer_or("checkpoint_interval", o.checkpoint_interval, 0);
    if (const json* probes = r.optional_array("probes")) {
        o.probes =
            parse_list<ProbeConfig>(*probes, r.path_of("probes"),
                                    [&](const ObjectReader& p) { return parse_probe(p, labels); });
    }
    return o;
}

// ---------------------------------------------------------------------------------------------
json law_json(const DamageLaw& law) {
    json j = json::object();
    j["type"] = to_string(law.type);
    if (law.type == LawType::Elastic)
        return j;
    j["u_ult"] = law.u_ult;
    if (law.type >= LawType::Bilinear)
        j["delta1"] = law.delta1;
    if (law.type >= LawType::Trilinear) {
        j["delta2"] = law.delta2;
        j["k_red"] = law.k_red;
    }
    if (law.type == LawType::Nonlinear)
        j["beta"] = law.beta;
    return j;
}

json region_json(const Region& g) {
    json j = json::object();
    j["shape"] = to_string(g.shape);
    switch (g.shape) {
    case RegionShape::All:
        break;
    case RegionShape::Box:
        j["min"] = g.min;
        j["max"] = g.max;
        break;
    case RegionShape::Cylinder:
        j["center"] = g.center;
        j["axis"] = config::name_of(kAxes, g.axis);
        j["radius"] = g.radius;
        if (std::isfinite(g.axis_min))
            j["min"] = g.axis_min;
        if (std::isfinite(g.axis_max))
            j["max"] = g.axis_max;
        break;
    case RegionShape::Sphere:
        j["center"] = g.center;
        j["radius"] = g.radius;
        break;
    case RegionShape::Face:
        j["face"] = config::name_of(kFaces, 2 * g.axis + (g.side > 0 ? 1 : 0));
        if (g.depth)
            j["depth"] = *g.depth;
        break;
    }
    return j;
}

json components_json(const std::array<bool, 3>& components) {
    json j = json::array();
    for (std::size_t k = 0; k < 3; ++k) {
        if (components[k])
            j.push_back(config::name_of(kAxes, static_cast<int>(k)));
    }
    return j;
}

json boundary_json(const BoundaryConfig& b) {
    json j = json::object();
    j["name"] = b.name;
    j["type"] = to_string(b.type);
    j["region"] = region_json(b.region);
    switch (b.type) {
    case BoundaryType::Fixed:
        j["components"] = components_json(b.components);
        break;
    case BoundaryType::Velocity:
        j["velocity"] = b.velocity;
        j["components"] = components_json(b.components);
        j["start"] = b.start;
        if (std::isfinite(b.end))
            j["end"] = b.end;
        j["after"] = config::name_of(kAfterEnd, b.after);
        if (b.area)
            j["area"] = *b.area;
        if (b.gauge_length)
            j["gauge_length"] = *b.gauge_length;
        break;
    case BoundaryType::Pressure:
        j["normal"] = b.normal;
        j["history"] = {{"type", "table"}, {"t", b.pressure.t}, {"value", b.pressure.value}};
        if (b.area_per_particle)
            j["area_per_particle"] = *b.area_per_particle;
        break;
    case BoundaryType::Viscous:
        j["normal"] = b.normal;
        if (b.area_per_particle)
            j["area_per_particle"] = *b.area_per_particle;
        break;
    }
    return j;
}

json solver_json(const SolverConfig& s) {
    json j = json::object();
    if (s.dt)
        j["dt"] = *s.dt;
    j["dt_safety"] = s.dt_safety;
    if (s.steps)
        j["steps"] = *s.steps;
    if (s.duration)
        j["duration"] = *s.duration;
    j["shear_formulation"] = to_string(s.shear);
    json damping = json::object();
    damping["type"] = to_string(s.damping);
    if (s.damping == DampingType::Local)
        damping["alpha"] = s.damping_alpha;
    if (s.damping == DampingType::Viscous)
        damping["c"] = s.damping_c;
    j["damping"] = damping;
    j["contacts"] = s.contacts;
    j["new_contacts"] = s.new_contacts;
    j["contact_interval"] = s.contact_interval;
    j["gravity"] = s.gravity;
    return j;
}

json output_json(const OutputConfig& o) {
    json j = json::object();
    j["frame_interval"] = o.frame_interval;
    json fields = json::array();
    for (Field f : o.fields)
        fields.push_back(to_string(f));
    j["fields"] = fields;
    j["history_interval"] = o.history_interval;
    j["progress_interval"] = o.progress_interval;
    j["checkpoint_interval"] = o.checkpoint_interval;
    json probes = json::array();
    for (const ProbeConfig& p : o.probes) {
        json probe = json::object();
        probe["name"] = p.name;
        probe["position"] = p.position;
        probes.push_back(probe);
    }
    j["probes"] = probes;
    return j;
}

} // namespace

// ---------------------------------------------------------------------------------------------
ModelConfig parse_model_config(const json& root) {
    const ObjectReader r(root, "");
    const json& format = r.required("format");
    if (!format.is_string() || format.get_ref<const std::string&>() != kFormatName) {
        r.fail("format",
               show(format) + " is not allowed: must be \"" + std::string(kFormatName) + "\"");
    }
    if (r.integer("version", INT64_MIN) != kModelFormatVersion) {
        r.fail("version", show(r.required("version")) + " is not supported: must be " +
                              std::to_string(kModelFormatVersion));
    }
    r.allow({"format", "version", "name", "description", "lattice", "domain", "materials",
             "boundaries", "initial", "solver", "output"});

    ModelConfig c;
    c.version = kModelFormatVersion;
    c.name = read_identifier(r, "name", kMaxModelNameChars, "._-");
    c.description = r.string_or("description", "");
    c.lattice = parse_lattice(r.object("lattice"));
    if (const auto domain = r.optional_object("domain"))
        c.domain = parse_domain(*domain);

    const json& materials = r.array("materials");
    if (materials.empty()) {
        r.fail("materials", "[] is not allowed: at least 1 material is required");
    }
    NameRegistry material_names("material names must be unique");
    c.materials =
        parse_list<MaterialConfig>(materials, r.path_of("materials"), [&](const ObjectReader& m) {
            return parse_material(m, material_names);
        });

    NameRegistry labels("boundary and probe names must be unique");
    if (const json* boundaries = r.optional_array("boundaries")) {
        c.boundaries = parse_list<BoundaryConfig>(
            *boundaries, r.path_of("boundaries"),
            [&](const ObjectReader& b) { return parse_boundary(b, labels); });
    }
    if (const json* initial = r.optional_array("initial")) {
        c.initial = parse_list<InitialCondition>(*initial, r.path_of("initial"), parse_initial);
    }
    c.solver = parse_solver(r.object("solver"));
    if (const auto output = r.optional_object("output"))
        c.output = parse_output(*output, labels);
    return c;
}

ModelConfig parse_model_config_text(const std::string& text) {
    if (text.size() > kMaxConfigBytes) {
        config::fail("", "the text is longer than the limit of " + std::to_string(kMaxConfigBytes) +
                             " bytes");
    }
    return parse_model_config(config::parse_json_text(text));
}

ModelConfig load_model_config(const std::filesystem::path& model_json) {
    const std::string name = "\"" + model_json.string() + "\"";
    std::error_code ec;
    if (std::filesystem::is_directory(model_json, ec)) {
        throw Error(ErrorCode::Io, "cannot read model file " + name + ": it is a directory");
    }
    std::ifstream in(model_json, std::ios::binary);
    if (!in) {
        throw Error(ErrorCode::Io, "cannot open model file " + name + ": " +
                                       std::error_code(errno, std::generic_category()).message());
    }
    // One byte more than the limit, so that parse_model_config_text sees an oversize file.
    std::string text(kMaxConfigBytes + 1, '\0');
    in.read(text.data(), static_cast<std::streamsize>(text.size()));
    if (in.bad())
        throw Error(ErrorCode::Io, "cannot read model file " + name);
    text.resize(static_cast<std::size_t>(in.gcount()));
    return parse_model_config_text(text);
}

json to_json(const ModelConfig& c) {
    json j = json::object();
    j["format"] = kFormatName;
    j["version"] = c.version;
    j["name"] = c.name;
    j["description"] = c.description;

    json lattice = json::object();
    lattice["type"] = to_string(c.lattice.type);
    lattice["spacing"] = c.lattice.spacing;
    if (c.lattice.type == LatticeType::Random)
        lattice["cutoff"] = c.lattice.cutoff;
    j["lattice"] = lattice;

    const DomainConfig& d = c.domain;
    json domain = json::object();
    domain["periodic"] = d.periodic;
    if (d.box_min)
        domain["box_min"] = *d.box_min;
    if (d.box_max)
        domain["box_max"] = *d.box_max;
    if (d.periodic[0] || d.periodic[1] || d.periodic[2])
        domain["macro_strain"] = d.macro_strain;
    j["domain"] = domain;

    json materials = json::array();
    for (const MaterialConfig& m : c.materials) {
        json material = json::object();
        material["name"] = m.name;
        material["youngs_modulus"] = m.youngs_modulus;
        material["poisson_ratio"] = m.poisson_ratio;
        material["density"] = m.density;
        material["law"] = law_json(m.normal);
        if (m.shear)
            material["shear_law"] = law_json(*m.shear);
        material["friction"] = m.friction;
        materials.push_back(material);
    }
    j["materials"] = materials;

    json boundaries = json::array();
    for (const BoundaryConfig& b : c.boundaries)
        boundaries.push_back(boundary_json(b));
    j["boundaries"] = boundaries;

    json initial = json::array();
    for (const InitialCondition& ic : c.initial) {
        json item = json::object();
        item["region"] = region_json(ic.region);
        item["velocity"] = ic.velocity;
        item["displacement"] = ic.displacement;
        initial.push_back(item);
    }
    j["initial"] = initial;

    j["solver"] = solver_json(c.solver);
    j["output"] = output_json(c.output);
    return j;
}

std::int64_t total_steps(const SolverConfig& solver, double dt) {
    if (solver.steps)
        return *solver.steps;
    if (!solver.duration || !(dt > 0) || !std::isfinite(dt)) {
        throw Error(ErrorCode::Internal,
                    "total_steps: needs solver.steps, or solver.duration and a time step > 0");
    }
    const double steps = std::ceil(*solver.duration / dt - 1e-9);
    // 2^63: the first double that does not fit an int64.
    if (!(steps < 9223372036854775808.0)) {
        config::fail("solver.duration", show(*solver.duration) + " s at dt = " + show(dt) +
                                            " s takes 2^63 steps or more");
    }
    return std::max<std::int64_t>(1, static_cast<std::int64_t>(steps));
}

// ---------------------------------------------------------------------------------------------
const char* to_string(LatticeType type) {
    switch (type) {
    case LatticeType::SC18:
        return "sc18";
    case LatticeType::FCC12:
        return "fcc12";
    case LatticeType::Random:
        return "random";
    }
    return "?";
}
const char* to_string(LawType type) {
    switch (type) {
    case LawType::Elastic:
        return "elastic";
    case LawType::Brittle:
        return "brittle";
    case LawType::Bilinear:
        return "bilinear";
    case LawType::Trilinear:
        return "trilinear";
    case LawType::Nonlinear:
        return "nonlinear";
    }
    return "?";
}
const char* to_string(RegionShape shape) {
    switch (shape) {
    case RegionShape::All:
        return "all";
    case RegionShape::Box:
        return "box";
    case RegionShape::Cylinder:
        return "cylinder";
    case RegionShape::Sphere:
        return "sphere";
    case RegionShape::Face:
        return "face";
    }
    return "?";
}
const char* to_string(BoundaryType type) {
    switch (type) {
    case BoundaryType::Fixed:
        return "fixed";
    case BoundaryType::Velocity:
        return "velocity";
    case BoundaryType::Pressure:
        return "pressure";
    case BoundaryType::Viscous:
        return "viscous";
    }
    return "?";
}
const char* to_string(ShearForm form) {
    switch (form) {
    case ShearForm::Energy:
        return "energy";
    case ShearForm::Pairwise:
        return "pairwise";
    }
    return "?";
}
const char* to_string(DampingType type) {
    switch (type) {
    case DampingType::None:
        return "none";
    case DampingType::Local:
        return "local";
    case DampingType::Viscous:
        return "viscous";
    }
    return "?";
}
const char* to_string(Field field) {
    switch (field) {
    case Field::Displacement:
        return "displacement";
    case Field::Velocity:
        return "velocity";
    case Field::Strain:
        return "strain";
    case Field::Damage:
        return "damage";
    }
    return "?";
}

} // namespace dlsm
