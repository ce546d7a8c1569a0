// model.json parser and validator (model_config.hpp): valid models, the canonical round trip,
// and one check per class of bad input asserting the error path and the message.
#include <catch2/catch.hpp>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include <unistd.h>

#include <nlohmann/json.hpp>

#include "dlsm/base/error.hpp"
#include "dlsm/model/model_config.hpp"

using Catch::Matchers::Contains;
using nlohmann::json;

namespace {

json minimal_model() {
    return json::parse(R"({
        "format": "dlsm-model",
        "version": 1,
        "name": "tension-bar",
        "lattice": {"spacing": 0.001},
        "materials": [{"name": "rock", "youngs_modulus": 5e10, "poisson_ratio": 0.2,
                       "density": 2700}],
        "solver": {"steps": 100}
    })");
}

// Uses every key of the schema (and every shape, law, history and boundary type).
json maximal_model() {
    return json::parse(R"({
        "format": "dlsm-model",
        "version": 1,
        "name": "max_model.v1",
        "description": "every key",
        "lattice": {"type": "random", "spacing": 0.002, "cutoff": 0.003},
        "domain": {"periodic": [true, false, false], "box_min": [0, 0, 0],
                   "box_max": [0.1, 0.05, 0.05], "macro_strain": [1e-4, 0, 0, 0, 0, 2e-5]},
        "materials": [
            {"name": "granite", "youngs_modulus": 5e10, "poisson_ratio": 0.2, "density": 2650,
             "law": {"type": "nonlinear", "u_ult": 1e-5, "delta1": 0.3, "delta2": 0.6,
                     "k_red": 0.5, "beta": 0.4},
             "shear_law": {"type": "trilinear", "u_ult": 2e-5, "delta1": 0.2, "delta2": 0.7,
                           "k_red": 0.25},
             "friction": 0.6},
            {"name": "steel", "youngs_modulus": 2.1e11, "poisson_ratio": 0.25, "density": 7850,
             "law": {"type": "elastic"}},
            {"name": "glass", "youngs_modulus": 7e10, "poisson_ratio": 0.22, "density": 2500,
             "law": {"type": "brittle", "u_ult": 1e-6},
             "shear_law": {"type": "bilinear", "u_ult": 3e-6, "delta1": 0.5}}
        ],
        "boundaries": [
            {"name": "base", "type": "fixed",
             "region": {"shape": "face", "face": "z-", "depth": 0.001}, "components": ["z"]},
            {"name": "platen", "type": "velocity",
             "region": {"shape": "box", "min": [0, 0, 0.09], "max": [0.1, 0.05, 0.1]},
             "velocity": [0, 0, -0.01], "components": ["x", "z"], "start": 0.001, "end": 0.5,
             "after": "hold", "area": 0.005, "gauge_length": 0.1},
            {"name": "blast", "type": "pressure",
             "region": {"shape": "cylinder", "center": [0.05, 0.025, 0], "axis": "z",
                        "radius": 0.005, "min": 0.01, "max": 0.04},
             "normal": [0, 0, 2],
             "history": {"type": "triangular", "peak": 1e8, "rise": 1e-5, "duration": 5e-5},
             "area_per_particle": 4e-6},
            {"name": "confine", "type": "pressure", "region": {"shape": "face", "face": "y+"},
             "normal": [0, 3, 4],
             "history": {"type": "table", "t": [0, 0.001, 0.002], "value": [0, 1e6, 1e6]}},
            {"name": "hydro", "type": "pressure", "region": {"shape": "all"},
             "normal": [1, 1, 1], "history": {"type": "constant", "value": 2e5}},
            {"name": "far-field", "type": "viscous",
             "region": {"shape": "face", "face": "x+", "depth": 0.004}, "normal": [1, 0, 0],
             "area_per_particle": 4e-6}
        ],
        "initial": [
            {"region": {"shape": "sphere", "center": [0.05, 0.025, 0.025], "radius": 0.01},
             "velocity": [1, 0, 0], "displacement": [1e-6, 0, 0]}
        ],
        "solver": {"dt": 1e-8, "dt_safety": 0.4, "duration": 1e-4,
                   "shear_formulation": "pairwise", "damping": {"type": "local", "alpha": 0.8},
                   "contacts": false, "new_contacts": true, "contact_interval": 5,
                   "gravity": [0, 0, -9.81]},
        "output": {"frame_interval": 100, "fields": ["damage", "velocity"],
                   "history_interval": 20, "progress_interval": 50, "checkpoint_interval": 1000,
                   "probes": [{"name": "centre", "position": [0.05, 0.025, 0.025]},
                              {"name": "top_probe", "position": [0.05, 0.025, 0.1]}]}
    })");
}

json with(json model, const std::string& pointer, json value) {
    model[json::json_pointer(pointer)] = std::move(value);
    return model;
}

json without(json model, const std::string& pointer) {
    const json::json_pointer p(pointer);
    model[p.parent_pointer()].erase(p.back());
    return model;
}

// Runs `parse` and requires a ConfigError at `path` whose text contains every fragment.
template <class Parse>
void require_thrown(Parse&& parse, const std::string& path,
                    const std::vector<std::string>& fragments) {
    try {
        parse();
    } catch (const dlsm::ConfigError& e) {
        INFO("error: " << e.what());
        CHECK(e.code() == dlsm::ErrorCode::InvalidConfig);
        CHECK(e.path() == path);
        for (const std::string& fragment : fragments)
            CHECK_THAT(e.what(), Contains(fragment));
        return;
    }
    FAIL("no ConfigError; expected one at \"" << path << "\"");
}

void require_error(const json& model, const std::string& path,
                   const std::vector<std::string>& fragments) {
    require_thrown([&] { (void)dlsm::parse_model_config(model); }, path, fragments);
}

void require_text_error(const std::string& text, const std::string& path,
                        const std::vector<std::string>& fragments) {
    require_thrown([&] { (void)dlsm::parse_model_config_text(text); }, path, fragments);
}

// One bad value: `pointer` (JSON pointer into the base model) set to `value`.
struct BadValue {
    std::string pointer;
    json value;
    std::string path;
    std::vector<std::string> fragments;
};

void require_errors(const json& base, const std::vector<BadValue>& cases) {
    for (const BadValue& c : cases) {
        DYNAMIC_SECTION(c.pointer << " = " << c.value.dump()) {
            require_error(with(base, c.pointer, c.value), c.path, c.fragments);
        }
    }
}

// One missing key: `pointer` removed from the base model.
struct Missing {
    std::string pointer;
    std::string path;
};

void require_missing(const json& base, const std::vector<Missing>& cases) {
    for (const Missing& c : cases) {
        DYNAMIC_SECTION("without " << c.pointer) {
            require_error(without(base, c.pointer), c.path, {"is required"});
        }
    }
}

json round_trip(const json& canonical) {
    return dlsm::to_json(dlsm::parse_model_config(canonical));
}

} // namespace

// ---------------------------------------------------------------------------------------------
TEST_CASE("a minimal model takes every default", "[model_config]") {
    const dlsm::ModelConfig c = dlsm::parse_model_config(minimal_model());
    CHECK(c.version == dlsm::kModelFormatVersion);
    CHECK(c.name == "tension-bar");
    CHECK(c.description.empty());
    CHECK(c.lattice.type == dlsm::LatticeType::SC18);
    CHECK(c.lattice.spacing == 0.001);
    CHECK(c.domain.periodic == std::array<bool, 3>{false, false, false});
    CHECK_FALSE(c.domain.box_min);
    CHECK(c.domain.macro_strain == dlsm::Sym6{});
    REQUIRE(c.materials.size() == 1);
    const dlsm::MaterialConfig& m = c.materials[0];
    CHECK(m.name == "rock");
    CHECK(m.youngs_modulus == 5e10);
    CHECK(m.poisson_ratio == 0.2);
    CHECK(m.density == 2700);
    CHECK(m.normal.type == dlsm::LawType::Elastic);
    CHECK_FALSE(m.shear);
    CHECK(m.friction == 0);
    CHECK(c.boundaries.empty());
    CHECK(c.initial.empty());
    CHECK_FALSE(c.solver.dt);
    CHECK(c.solver.dt_safety == 0.5);
    CHECK(c.solver.steps == 100);
    CHECK_FALSE(c.solver.duration);
    CHECK(c.solver.shear == dlsm::ShearForm::Energy);
    CHECK(c.solver.damping == dlsm::DampingType::None);
    CHECK(c.solver.contacts);
    CHECK_FALSE(c.solver.new_contacts);
    CHECK(c.solver.contact_interval == 10);
    CHECK(c.solver.gravity == dlsm::Vec3{});
    CHECK(c.output.frame_interval == 0);
    CHECK(c.output.fields == std::vector<dlsm::Field>{dlsm::Field::Displacement,
                                                      dlsm::Field::Velocity, dlsm::Field::Strain,
                                                      dlsm::Field::Damage});
    CHECK(c.output.history_interval == 10);
    CHECK(c.output.progress_interval == 100);
    CHECK(c.output.checkpoint_interval == 0);
    CHECK(c.output.probes.empty());
}

TEST_CASE("a maximal model reads every key", "[model_config]") {
    const dlsm::ModelConfig c = dlsm::parse_model_config(maximal_model());
    CHECK(c.name == "max_model.v1");
    CHECK(c.description == "every key");
    CHECK(c.lattice.type == dlsm::LatticeType::Random);
    CHECK(c.lattice.cutoff == 0.003);
    CHECK(c.domain.periodic == std::array<bool, 3>{true, false, false});
    CHECK(c.domain.box_max == dlsm::Vec3{0.1, 0.05, 0.05});
    CHECK(c.domain.macro_strain == dlsm::Sym6{1e-4, 0, 0, 0, 0, 2e-5});

    REQUIRE(c.materials.size() == 3);
    const dlsm::DamageLaw& nonlinear = c.materials[0].normal;
    CHECK(nonlinear.type == dlsm::LawType::Nonlinear);
    CHECK(nonlinear.u_ult == 1e-5);
    CHECK(nonlinear.delta1 == 0.3);
    CHECK(nonlinear.delta2 == 0.6);
    CHECK(nonlinear.k_red == 0.5);
    CHECK(nonlinear.beta == 0.4);
    REQUIRE(c.materials[0].shear);
    CHECK(c.materials[0].shear->type == dlsm::LawType::Trilinear);
    CHECK(c.materials[0].shear->k_red == 0.25);
    CHECK(c.materials[0].friction == 0.6);
    CHECK(c.materials[1].poisson_ratio == 0.25);
    const dlsm::DamageLaw& brittle = c.materials[2].normal;
    CHECK(brittle.type == dlsm::LawType::Brittle);
    CHECK(brittle.u_ult == 1e-6);
    CHECK(brittle.delta1 == 1);
    CHECK(brittle.delta2 == 1);
    CHECK(brittle.k_red == 0);
    const dlsm::DamageLaw& bilinear = *c.materials[2].shear;
    CHECK(bilinear.type == dlsm::LawType::Bilinear);
    CHECK(bilinear.delta1 == 0.5);
    CHECK(bilinear.delta2 == 1);
    CHECK(bilinear.k_red == 0);

    REQUIRE(c.boundaries.size() == 6);
    const dlsm::BoundaryConfig& base = c.boundaries[0];
    CHECK(base.type == dlsm::BoundaryType::Fixed);
    CHECK(base.components == std::array<bool, 3>{false, false, true});
    CHECK(base.region.shape == dlsm::RegionShape::Face);
    CHECK(base.region.axis == 2);
    CHECK(base.region.side == -1);
    CHECK(base.region.depth == 0.001);

    const dlsm::BoundaryConfig& platen = c.boundaries[1];
    CHECK(platen.type == dlsm::BoundaryType::Velocity);
    CHECK(platen.region.shape == dlsm::RegionShape::Box);
    CHECK(platen.region.min == dlsm::Vec3{0, 0, 0.09});
    CHECK(platen.region.max == dlsm::Vec3{0.1, 0.05, 0.1});
    CHECK(platen.velocity == dlsm::Vec3{0, 0, -0.01});
    CHECK(platen.components == std::array<bool, 3>{true, false, true});
    CHECK(platen.start == 0.001);
    CHECK(platen.end == 0.5);
    CHECK(platen.after == dlsm::AfterEnd::Hold);
    CHECK(platen.area == 0.005);
    CHECK(platen.gauge_length == 0.1);

    const dlsm::BoundaryConfig& blast = c.boundaries[2];
    CHECK(blast.region.shape == dlsm::RegionShape::Cylinder);
    CHECK(blast.region.center == dlsm::Vec3{0.05, 0.025, 0});
    CHECK(blast.region.axis == 2);
    CHECK(blast.region.radius == 0.005);
    CHECK(blast.region.axis_min == 0.01);
    CHECK(blast.region.axis_max == 0.04);
    CHECK(blast.normal == dlsm::Vec3{0, 0, 1});
    CHECK(blast.pressure.t == std::vector<double>{0, 1e-5, 5e-5});
    CHECK(blast.pressure.value == std::vector<double>{0, 1e8, 0});
    CHECK(blast.area_per_particle == 4e-6);

    const dlsm::BoundaryConfig& confine = c.boundaries[3];
    CHECK(confine.region.axis == 1);
    CHECK(confine.region.side == 1);
    CHECK_FALSE(confine.region.depth);
    CHECK(confine.normal[1] == Approx(0.6).epsilon(1e-15));
    CHECK(confine.normal[2] == Approx(0.8).epsilon(1e-15));
    CHECK(confine.pressure.t == std::vector<double>{0, 0.001, 0.002});
    CHECK(confine.pressure.value == std::vector<double>{0, 1e6, 1e6});
    CHECK_FALSE(confine.area_per_particle);

    const dlsm::BoundaryConfig& hydro = c.boundaries[4];
    CHECK(hydro.region.shape == dlsm::RegionShape::All);
    CHECK(std::hypot(hydro.normal[0], hydro.normal[1], hydro.normal[2]) ==
          Approx(1).epsilon(1e-15));
    CHECK(hydro.pressure.t == std::vector<double>{0});
    CHECK(hydro.pressure.value == std::vector<double>{2e5});

    const dlsm::BoundaryConfig& far = c.boundaries[5];
    CHECK(far.type == dlsm::BoundaryType::Viscous);
    CHECK(far.region.axis == 0);
    CHECK(far.region.side == 1);
    CHECK(far.normal == dlsm::Vec3{1, 0, 0});

    REQUIRE(c.initial.size() == 1);
    CHECK(c.initial[0].region.shape == dlsm::RegionShape::Sphere);
    CHECK(c.initial[0].region.radius == 0.01);
    CHECK(c.initial[0].velocity == dlsm::Vec3{1, 0, 0});
    CHECK(c.initial[0].displacement == dlsm::Vec3{1e-6, 0, 0});

    CHECK(c.solver.dt == 1e-8);
    CHECK(c.solver.dt_safety == 0.4);
    CHECK_FALSE(c.solver.steps);
    CHECK(c.solver.duration == 1e-4);
    CHECK(c.solver.shear == dlsm::ShearForm::Pairwise);
    CHECK(c.solver.damping == dlsm::DampingType::Local);
    CHECK(c.solver.damping_alpha == 0.8);
    CHECK_FALSE(c.solver.contacts);
    CHECK(c.solver.new_contacts);
    CHECK(c.solver.contact_interval == 5);
    CHECK(c.solver.gravity == dlsm::Vec3{0, 0, -9.81});

    CHECK(c.output.frame_interval == 100);
    CHECK(c.output.fields == std::vector<dlsm::Field>{dlsm::Field::Damage, dlsm::Field::Velocity});
    CHECK(c.output.history_interval == 20);
    CHECK(c.output.progress_interval == 50);
    CHECK(c.output.checkpoint_interval == 1000);
    REQUIRE(c.output.probes.size() == 2);
    CHECK(c.output.probes[1].name == "top_probe");
    CHECK(c.output.probes[1].position == dlsm::Vec3{0.05, 0.025, 0.1});
}

TEST_CASE("viscous damping and the optional defaults it leaves", "[model_config]") {
    const json model = with(minimal_model(), "/solver/damping", {{"type", "viscous"}, {"c", 50}});
    const dlsm::ModelConfig c = dlsm::parse_model_config(model);
    CHECK(c.solver.damping == dlsm::DampingType::Viscous);
    CHECK(c.solver.damping_c == 50);
    const json local = with(minimal_model(), "/solver/damping", {{"type", "local"}});
    CHECK(dlsm::parse_model_config(local).solver.damping_alpha == 0.7);
}

TEST_CASE("to_json is canonical: parsing it reproduces the configuration", "[model_config]") {
    for (const json& model :
         {minimal_model(), maximal_model(),
          with(minimal_model(), "/solver/damping", {{"type", "viscous"}, {"c", 0.1 + 0.2}})}) {
        const json canonical = dlsm::to_json(dlsm::parse_model_config(model));
        CHECK(round_trip(canonical) == canonical);
        // Through text too: the dump keeps every double exactly.
        CHECK(dlsm::to_json(dlsm::parse_model_config_text(canonical.dump(2))) == canonical);
    }
    SECTION("every field is written") {
        const json canonical = dlsm::to_json(dlsm::parse_model_config(minimal_model()));
        CHECK(canonical["lattice"]["type"] == "sc18");
        CHECK(canonical["solver"]["dt_safety"] == 0.5);
        CHECK(canonical["solver"]["damping"] == json{{"type", "none"}});
        CHECK(canonical["output"]["fields"] ==
              json::array({"displacement", "velocity", "strain", "damage"}));
        CHECK(canonical["materials"][0]["law"] == json{{"type", "elastic"}});
        CHECK_FALSE(canonical["solver"].contains("dt"));
        CHECK_FALSE(canonical["lattice"].contains("cutoff"));
    }
    SECTION("histories are written as tables") {
        const json canonical = dlsm::to_json(dlsm::parse_model_config(maximal_model()));
        CHECK(canonical["boundaries"][2]["history"] ==
              json{{"type", "table"}, {"t", {0, 1e-5, 5e-5}}, {"value", {0, 1e8, 0}}});
        CHECK(canonical["boundaries"][2]["normal"] == json::array({0.0, 0.0, 1.0}));
        CHECK_FALSE(canonical["boundaries"][1]["region"].contains("axis"));
    }
    SECTION("a configuration built in code") {
        dlsm::ModelConfig c = dlsm::parse_model_config(minimal_model());
        dlsm::BoundaryConfig b;
        b.name = "cyl";
        b.type = dlsm::BoundaryType::Velocity;
        b.region.shape = dlsm::RegionShape::Cylinder;
        b.region.axis = 0;
        b.region.radius = 0.1 + 0.2;
        b.region.axis_max = 1.0 / 3.0;
        b.velocity = {1.0 / 7.0, 0, 0};
        c.boundaries.push_back(b);
        const json canonical = dlsm::to_json(c);
        CHECK_FALSE(canonical["boundaries"][0]["region"].contains("min"));
        CHECK_FALSE(canonical["boundaries"][0].contains("end"));
        const dlsm::ModelConfig back = dlsm::parse_model_config(canonical);
        CHECK(back.boundaries[0].region.radius == 0.1 + 0.2);
        CHECK(back.boundaries[0].region.axis_min == -dlsm::kInfinity);
        CHECK(back.boundaries[0].region.axis_max == 1.0 / 3.0);
        CHECK(back.boundaries[0].end == dlsm::kInfinity);
        CHECK(dlsm::to_json(back) == canonical);
    }
}

// ---------------------------------------------------------------------------------------------
TEST_CASE("missing required keys are named by their path", "[model_config][errors]") {
    // clang-format off
    require_missing(minimal_model(), {
        {"/format", "format"},
        {"/version", "version"},
        {"/name", "name"},
        {"/lattice", "lattice"},
        {"/lattice/spacing", "lattice.spacing"},
        {"/materials", "materials"},
        {"/materials/0/name", "materials[0].name"},
        {"/materials/0/youngs_modulus", "materials[0].youngs_modulus"},
        {"/materials/0/poisson_ratio", "materials[0].poisson_ratio"},
        {"/materials/0/density", "materials[0].density"},
        {"/solver", "solver"},
    });
    require_missing(maximal_model(), {
        {"/lattice/cutoff", "lattice.cutoff"},
        {"/domain/box_min", "domain.box_min"},
        {"/domain/box_max", "domain.box_max"},
        {"/materials/0/law/type", "materials[0].law.type"},
        {"/materials/0/law/u_ult", "materials[0].law.u_ult"},
        {"/materials/0/law/delta2", "materials[0].law.delta2"},
        {"/materials/0/law/k_red", "materials[0].law.k_red"},
        {"/boundaries/0/name", "boundaries[0].name"},
        {"/boundaries/0/type", "boundaries[0].type"},
        {"/boundaries/0/region", "boundaries[0].region"},
        {"/boundaries/0/region/face", "boundaries[0].region.face"},
        {"/boundaries/1/velocity", "boundaries[1].velocity"},
        {"/boundaries/1/region/min", "boundaries[1].region.min"},
        {"/boundaries/2/normal", "boundaries[2].normal"},
        {"/boundaries/2/history", "boundaries[2].history"},
        {"/boundaries/2/history/rise", "boundaries[2].history.rise"},
        {"/boundaries/2/region/axis", "boundaries[2].region.axis"},
        {"/boundaries/3/history/value", "boundaries[3].history.value"},
        {"/boundaries/4/region/shape", "boundaries[4].region.shape"},
        {"/initial/0/region", "initial[0].region"},
        {"/initial/0/region/center", "initial[0].region.center"},
        {"/output/probes/0/position", "output.probes[0].position"},
    });
    // clang-format on
    SECTION("viscous damping needs its coefficient") {
        require_error(with(minimal_model(), "/solver/damping", {{"type", "viscous"}}),
                      "solver.damping.c", {"is required"});
    }
}

TEST_CASE("steps and duration: exactly one", "[model_config][errors]") {
    SECTION("neither") {
        require_error(without(minimal_model(), "/solver/steps"), "solver",
                      {"exactly one of \"steps\" and \"duration\" is required", "neither"});
    }
    SECTION("both") {
        require_error(with(minimal_model(), "/solver/duration", 1e-3), "solver",
                      {"exactly one of \"steps\" and \"duration\" is required", "both"});
    }
}

TEST_CASE("unknown keys are refused with the allowed keys", "[model_config][errors]") {
    const json base = maximal_model();
    // clang-format off
    require_errors(base, {
        {"/colour", "red", "colour", {"unknown key", "\"lattice\"", "\"solver\"", "\"output\""}},
        {"/solver/step", 10, "solver.step", {"unknown key", "\"steps\"", "\"duration\""}},
        {"/domain/period", 1, "domain.period", {"unknown key", "\"periodic\""}},
        {"/materials/1/nu", 0.2, "materials[1].nu", {"unknown key", "\"poisson_ratio\""}},
        {"/boundaries/1/region/colour", "red", "boundaries[1].region.colour",
         {"unknown key", "\"min\"", "\"max\""}},
        {"/materials/0/law/gamma", 1, "materials[0].law.gamma", {"unknown key", "\"beta\""}},
        {"/output/probes/0/radius", 1, "output.probes[0].radius",
         {"unknown key", "\"name\", \"position\""}},
        {"/initial/0/acceleration", json::array({0, 0, 0}), "initial[0].acceleration",
         {"unknown key", "\"displacement\""}},
        {"/boundaries/0/colour", "red", "boundaries[0].colour", {"unknown key", "\"components\""}},
        {"/solver/damping/beta", 1, "solver.damping.beta", {"unknown key", "\"alpha\""}},
        {"/boundaries/3/history/slope", 1, "boundaries[3].history.slope",
         {"unknown key", "\"t\", \"value\""}},
    });
    // clang-format on
}

TEST_CASE("keys of another variant name the variant", "[model_config][errors]") {
    const json base = maximal_model();
    // clang-format off
    require_errors(base, {
        {"/boundaries/2/velocity", json::array({0, 0, 1}), "boundaries[2].velocity",
         {"not a parameter of a pressure boundary", "\"history\""}},
        {"/boundaries/1/history", {{"type", "constant"}, {"value", 1}}, "boundaries[1].history",
         {"not a parameter of a velocity boundary", "\"gauge_length\""}},
        {"/boundaries/0/velocity", json::array({0, 0, 1}), "boundaries[0].velocity",
         {"not a parameter of a fixed boundary", "\"components\""}},
        {"/boundaries/5/history", {{"type", "constant"}, {"value", 1}}, "boundaries[5].history",
         {"not a parameter of a viscous boundary"}},
        {"/boundaries/5/components", json::array({"x"}), "boundaries[5].components",
         {"not a parameter of a viscous boundary"}},
        {"/materials/1/law/u_ult", 1e-5, "materials[1].law.u_ult",
         {"not a parameter of an elastic law", "allowed keys: \"type\")"}},
        {"/materials/2/law/delta1", 0.5, "materials[2].law.delta1",
         {"not a parameter of a brittle law", "\"type\", \"u_ult\""}},
        {"/materials/2/shear_law/k_red", 0.5, "materials[2].shear_law.k_red",
         {"not a parameter of a bilinear law"}},
        {"/materials/0/shear_law/beta", 0.5, "materials[0].shear_law.beta",
         {"not a parameter of a trilinear law"}},
        {"/boundaries/1/region/radius", 1, "boundaries[1].region.radius",
         {"not a parameter of a region of shape \"box\""}},
        {"/initial/0/region/axis", "x", "initial[0].region.axis",
         {"not a parameter of a region of shape \"sphere\""}},
        {"/boundaries/4/region/min", json::array({0, 0, 0}), "boundaries[4].region.min",
         {"not a parameter of a region of shape \"all\""}},
        {"/boundaries/0/region/radius", 1, "boundaries[0].region.radius",
         {"not a parameter of a region of shape \"face\""}},
        {"/boundaries/3/history/peak", 1, "boundaries[3].history.peak",
         {"not a parameter of a table history"}},
        {"/boundaries/4/history/t", json::array({0}), "boundaries[4].history.t",
         {"not a parameter of a constant history"}},
        {"/boundaries/2/history/t", json::array({0}), "boundaries[2].history.t",
         {"not a parameter of a triangular history"}},
        {"/solver/damping/c", 1, "solver.damping.c",
         {"not a parameter of damping of type \"local\"", "\"alpha\""}},
    });
    // clang-format on
    SECTION("cutoff belongs to random lattices only") {
        for (const char* type : {"sc18", "fcc12"}) {
            require_error(with(base, "/lattice/type", type), "lattice.cutoff",
                          {"not a parameter of a lattice of type \"" + std::string(type) + "\""});
        }
    }
    SECTION("alpha belongs to local damping only") {
        require_error(with(minimal_model(), "/solver/damping", {{"type", "none"}, {"alpha", 0.5}}),
                      "solver.damping.alpha", {"not a parameter of damping of type \"none\""});
    }
}

TEST_CASE("wrong JSON types", "[model_config][errors]") {
    const json base = maximal_model();
    // clang-format off
    require_errors(base, {
        {"/materials/0/youngs_modulus", "5e10", "materials[0].youngs_modulus",
         {"\"5e10\" must be a number (Pa)"}},
        {"/output/history_interval", "10", "output.history_interval",
         {"\"10\" must be an integer"}},
        {"/output/frame_interval", 10.0, "output.frame_interval", {"10.0 must be an integer"}},
        {"/solver/contact_interval", 2.5, "solver.contact_interval", {"2.5 must be an integer"}},
        {"/version", 1.0, "version", {"1.0 must be an integer"}},
        {"/materials", json::object(), "materials", {"{} must be an array"}},
        {"/boundaries", {{"a", 1}}, "boundaries", {"must be an array"}},
        {"/solver/gravity", {{"x", 0}}, "solver.gravity",
         {"must be an array of 3 numbers (m/s^2)"}},
        {"/solver/gravity/2", "g", "solver.gravity[2]", {"\"g\" must be a number (m/s^2)"}},
        {"/lattice", "sc18", "lattice", {"\"sc18\" must be an object"}},
        {"/materials/0", 1, "materials[0]", {"1 must be an object"}},
        {"/boundaries/0/region", json::array(), "boundaries[0].region", {"must be an object"}},
        {"/name", 5, "name", {"5 must be a string"}},
        {"/description", json::array({"a"}), "description", {"must be a string"}},
        {"/solver/contacts", 1, "solver.contacts", {"1 must be true or false"}},
        {"/domain/periodic/1", "no", "domain.periodic[1]", {"must be true or false"}},
        {"/lattice/type", 18, "lattice.type", {"18 must be a string, one of \"sc18\""}},
        {"/output/fields", "damage", "output.fields", {"must be an array of distinct names"}},
        {"/boundaries/3/history/t", 0, "boundaries[3].history.t",
         {"0 must be an array of numbers (s)"}},
    });
    // clang-format on
    SECTION("steps as a float") {
        require_error(with(minimal_model(), "/solver/steps", 10.0), "solver.steps",
                      {"10.0 must be an integer"});
    }
    SECTION("steps beyond int64") {
        require_error(with(minimal_model(), "/solver/steps", UINT64_MAX), "solver.steps",
                      {"18446744073709551615", "must be < 2^63"});
    }
    SECTION("the root must be an object") {
        require_error(json::array({1, 2}), "", {"[1,2] must be an object"});
    }
}

TEST_CASE("numbers out of range name the value, the range and the unit", "[model_config][errors]") {
    const json base = maximal_model();
    // clang-format off
    require_errors(base, {
        {"/lattice/spacing", 0, "lattice.spacing", {"0 is not allowed: must be > 0 (m)"}},
        {"/lattice/cutoff", 0.002, "lattice.cutoff",
         {"0.002 is not allowed: must be > spacing = 0.002 (m)"}},
        {"/domain/box_max/0", 0, "domain.box_max[0]",
         {"0 is not allowed: must be > box_min[0] = 0 (m)"}},
        {"/materials/0/youngs_modulus", -5, "materials[0].youngs_modulus",
         {"-5 is not allowed: must be > 0 (Pa)"}},
        {"/materials/1/youngs_modulus", 0, "materials[1].youngs_modulus",
         {"0 is not allowed: must be > 0 (Pa)"}},
        {"/materials/0/poisson_ratio", -1, "materials[0].poisson_ratio",
         {"-1 is not allowed: must be in (-1, 0.5)"}},
        {"/materials/1/poisson_ratio", 0.5, "materials[1].poisson_ratio",
         {"0.5 is not allowed: must be in (-1, 0.5)"}},
        {"/materials/0/density", 0, "materials[0].density",
         {"0 is not allowed: must be > 0 (kg/m^3)"}},
        {"/materials/0/friction", -0.1, "materials[0].friction",
         {"-0.1 is not allowed: must be >= 0"}},
        {"/materials/0/law/u_ult", 0, "materials[0].law.u_ult",
         {"0 is not allowed: must be > 0 (m)"}},
        {"/materials/2/law/u_ult", -1e-6, "materials[2].law.u_ult",
         {"-1e-06 is not allowed: must be > 0 (m)"}},
        {"/materials/0/law/delta1", 0, "materials[0].law.delta1",
         {"0 is not allowed: must be in (0, 1)"}},
        {"/materials/2/shear_law/delta1", 1, "materials[2].shear_law.delta1",
         {"1 is not allowed: must be in (0, 1)"}},
        {"/materials/0/law/delta2", 0.3, "materials[0].law.delta2",
         {"0.3 is not allowed: must be > delta1 = 0.3 and < 1"}},
        {"/materials/0/shear_law/delta2", 0.1, "materials[0].shear_law.delta2",
         {"0.1 is not allowed: must be > delta1 = 0.2 and < 1"}},
        {"/materials/0/law/delta2", 1, "materials[0].law.delta2",
         {"1 is not allowed: must be > delta1 = 0.3 and < 1"}},
        {"/materials/0/law/k_red", 1.5, "materials[0].law.k_red",
         {"1.5 is not allowed: must be in [0, 1]"}},
        {"/materials/0/shear_law/k_red", -0.1, "materials[0].shear_law.k_red",
         {"-0.1 is not allowed: must be in [0, 1]"}},
        {"/materials/0/law/beta", 0, "materials[0].law.beta",
         {"0 is not allowed: must be in (0, 1]"}},
        {"/materials/0/law/beta", 1.1, "materials[0].law.beta",
         {"1.1 is not allowed: must be in (0, 1]"}},
        {"/boundaries/1/region/max/2", 0.08, "boundaries[1].region.max[2]",
         {"0.08 is not allowed: must be >= min[2] = 0.09 (m)"}},
        {"/boundaries/2/region/radius", 0, "boundaries[2].region.radius",
         {"0 is not allowed: must be > 0 (m)"}},
        {"/boundaries/2/region/max", 0.01, "boundaries[2].region.max",
         {"0.01 is not allowed: must be > min = 0.01 (m)"}},
        {"/initial/0/region/radius", -1, "initial[0].region.radius",
         {"-1 is not allowed: must be > 0 (m)"}},
        {"/boundaries/0/region/depth", 0, "boundaries[0].region.depth",
         {"0 is not allowed: must be > 0 (m)"}},
        {"/boundaries/1/start", -1, "boundaries[1].start", {"-1 is not allowed: must be >= 0 (s)"}},
        {"/boundaries/1/end", 0.001, "boundaries[1].end",
         {"0.001 is not allowed: must be > start = 0.001 (s)"}},
        {"/boundaries/1/area", 0, "boundaries[1].area", {"0 is not allowed: must be > 0 (m^2)"}},
        {"/boundaries/1/gauge_length", -0.1, "boundaries[1].gauge_length",
         {"-0.1 is not allowed: must be > 0 (m)"}},
        {"/boundaries/2/area_per_particle", 0, "boundaries[2].area_per_particle",
         {"0 is not allowed: must be > 0 (m^2)"}},
        {"/boundaries/5/area_per_particle", -1, "boundaries[5].area_per_particle",
         {"-1 is not allowed: must be > 0 (m^2)"}},
        {"/boundaries/2/history/rise", 0, "boundaries[2].history.rise",
         {"0 is not allowed: must be > 0 (s)"}},
        {"/boundaries/2/history/duration", 1e-5, "boundaries[2].history.duration",
         {"1e-05 is not allowed: must be > rise = 1e-05 (s)"}},
        {"/solver/dt", 0, "solver.dt", {"0 is not allowed: must be > 0 (s)"}},
        {"/solver/dt", -1e-8, "solver.dt", {"-1e-08 is not allowed: must be > 0 (s)"}},
        {"/solver/dt_safety", 1, "solver.dt_safety", {"1 is not allowed: must be in (0, 1)"}},
        {"/solver/dt_safety", 0, "solver.dt_safety", {"0 is not allowed: must be in (0, 1)"}},
        {"/solver/duration", 0, "solver.duration", {"0 is not allowed: must be > 0 (s)"}},
        {"/solver/damping/alpha", 1, "solver.damping.alpha",
         {"1 is not allowed: must be in [0, 1)"}},
        {"/solver/contact_interval", 0, "solver.contact_interval",
         {"0 is not allowed: must be >= 1"}},
        {"/output/frame_interval", -1, "output.frame_interval",
         {"-1 is not allowed: must be >= 0"}},
        {"/output/history_interval", 0, "output.history_interval",
         {"0 is not allowed: must be >= 1"}},
        {"/output/progress_interval", 0, "output.progress_interval",
         {"0 is not allowed: must be >= 1"}},
        {"/output/checkpoint_interval", -1, "output.checkpoint_interval",
         {"-1 is not allowed: must be >= 0"}},
    });
    // clang-format on
    SECTION("steps 0") {
        require_error(with(minimal_model(), "/solver/steps", 0), "solver.steps",
                      {"0 is not allowed: must be >= 1"});
    }
    SECTION("viscous damping coefficient below 0") {
        require_error(with(minimal_model(), "/solver/damping", {{"type", "viscous"}, {"c", -1}}),
                      "solver.damping.c", {"-1 is not allowed: must be >= 0 (1/s)"});
    }
    SECTION("the bounds themselves are accepted") {
        json model = base;
        model["materials"][0]["law"]["k_red"] = 1;
        model["materials"][0]["shear_law"]["k_red"] = 0;
        model["materials"][0]["law"]["beta"] = 1;
        model["materials"][0]["friction"] = 0;
        model["boundaries"][1]["start"] = 0;
        model["boundaries"][1]["region"]["max"] = {0, 0, 0.09}; // max = min: a plane
        model["solver"]["damping"]["alpha"] = 0;
        model["output"]["frame_interval"] = 0;
        CHECK_NOTHROW(dlsm::parse_model_config(model));
    }
}

TEST_CASE("Poisson's ratio limits depend on whether bonds can break", "[model_config][errors]") {
    const json brittle =
        with(minimal_model(), "/materials/0/law", {{"type", "brittle"}, {"u_ult", 1e-5}});
    SECTION("0.3 with a brittle law") {
        require_error(with(brittle, "/materials/0/poisson_ratio", 0.3),
                      "materials[0].poisson_ratio",
                      {"0.3 is not supported for a material whose bonds can break (law "
                       "\"brittle\"): allowed -1 < nu <= 0.25.",
                       "k_s = 3E(1-4nu)/(alpha(1+nu)(1-2nu)) is negative",
                       "docs/PHYSICS.md, \"Supported Poisson's ratios\""});
    }
    SECTION("the full message") {
        try {
            (void)dlsm::parse_model_config(with(brittle, "/materials/0/poisson_ratio", 0.3));
            FAIL("no error");
        } catch (const dlsm::ConfigError& e) {
            CHECK(std::string(e.what()) ==
                  "materials[0].poisson_ratio: 0.3 is not supported for a material whose bonds "
                  "can break (law \"brittle\"): allowed -1 < nu <= 0.25. Above 1/4 the shear "
                  "spring stiffness k_s = 3E(1-4nu)/(alpha(1+nu)(1-2nu)) is negative, and a "
                  "lattice with broken bonds or irregular surfaces is then unstable "
                  "(docs/PHYSICS.md, \"Supported Poisson's ratios\").");
        }
    }
    SECTION("0.3 with an elastic law and a breakable shear law") {
        json model = with(minimal_model(), "/materials/0/poisson_ratio", 0.3);
        model["materials"][0]["shear_law"] = {{"type", "brittle"}, {"u_ult", 1e-5}};
        require_error(model, "materials[0].poisson_ratio",
                      {"0.3 is not supported", "(shear_law \"brittle\")", "nu <= 0.25"});
    }
    SECTION("0.26 elastic: a holed block diverges there (test_stability)") {
        require_error(with(minimal_model(), "/materials/0/poisson_ratio", 0.26),
                      "materials[0].poisson_ratio",
                      {"0.26 is not supported for an elastic material: allowed -1 < nu <= 0.25",
                       "is negative", "10 % of its particles removed diverges at nu = 0.26",
                       "docs/PHYSICS.md"});
    }
    SECTION("the limits themselves are accepted") {
        CHECK_NOTHROW(dlsm::parse_model_config(with(brittle, "/materials/0/poisson_ratio", 0.25)));
        CHECK_NOTHROW(
            dlsm::parse_model_config(with(minimal_model(), "/materials/0/poisson_ratio", 0.25)));
        CHECK_NOTHROW(
            dlsm::parse_model_config(with(minimal_model(), "/materials/0/poisson_ratio", -0.99)));
    }
}

TEST_CASE("bad enumeration names list the allowed names", "[model_config][errors]") {
    const json base = maximal_model();
    // clang-format off
    require_errors(base, {
        {"/lattice/type", "hex", "lattice.type",
         {"\"hex\" is not one of \"sc18\", \"fcc12\", \"random\""}},
        {"/boundaries/0/type", "roller", "boundaries[0].type",
         {"\"roller\" is not one of \"fixed\", \"velocity\", \"pressure\", \"viscous\""}},
        {"/boundaries/0/region/shape", "cube", "boundaries[0].region.shape",
         {"\"cube\" is not one of \"all\", \"box\", \"cylinder\", \"sphere\", \"face\""}},
        {"/boundaries/0/region/face", "x", "boundaries[0].region.face",
         {"\"x\" is not one of \"x-\", \"x+\", \"y-\", \"y+\", \"z-\", \"z+\""}},
        {"/boundaries/2/region/axis", "w", "boundaries[2].region.axis",
         {"\"w\" is not one of \"x\", \"y\", \"z\""}},
        {"/materials/0/law/type", "plastic", "materials[0].law.type",
         {"\"plastic\" is not one of \"elastic\", \"brittle\", \"bilinear\", \"trilinear\", "
          "\"nonlinear\""}},
        {"/materials/0/shear_law", {{"type", "elastic"}}, "materials[0].shear_law.type",
         {"\"elastic\" is not allowed for a shear law: must be one of \"brittle\", "
          "\"bilinear\", \"trilinear\", \"nonlinear\""}},
        {"/solver/damping/type", "heavy", "solver.damping.type",
         {"\"heavy\" is not one of \"none\", \"local\", \"viscous\""}},
        {"/solver/shear_formulation", "pair", "solver.shear_formulation",
         {"\"pair\" is not one of \"energy\", \"pairwise\""}},
        {"/boundaries/1/after", "stop", "boundaries[1].after",
         {"\"stop\" is not one of \"free\", \"hold\""}},
        {"/output/fields/1", "stress", "output.fields[1]",
         {"\"stress\" is not one of \"displacement\", \"velocity\", \"strain\", \"damage\""}},
        {"/boundaries/0/components/0", "w", "boundaries[0].components[0]",
         {"\"w\" is not one of \"x\", \"y\", \"z\""}},
        {"/boundaries/2/history/type", "ramp", "boundaries[2].history.type",
         {"\"ramp\" is not one of \"triangular\", \"table\", \"constant\""}},
        {"/format", "dlsm-result", "format",
         {"\"dlsm-result\" is not allowed: must be \"dlsm-model\""}},
        {"/version", 2, "version", {"2 is not supported: must be 1"}},
    });
    // clang-format on
}

TEST_CASE("names: format and uniqueness", "[model_config][errors]") {
    const json base = maximal_model();
    // clang-format off
    require_errors(base, {
        {"/name", "tension bar", "name",
         {"\"tension bar\" is not allowed: must be 1 to 128 characters from A-Z a-z 0-9 . _ -"}},
        {"/name", "", "name", {"\"\" is not allowed: must be 1 to 128 characters"}},
        {"/name", std::string(129, 'a'), "name", {"must be 1 to 128 characters"}},
        {"/boundaries/0/name", "a.b", "boundaries[0].name",
         {"\"a.b\" is not allowed: must be 1 to 64 characters from A-Z a-z 0-9 _ -"}},
        {"/boundaries/0/name", std::string(65, 'b'), "boundaries[0].name",
         {"must be 1 to 64 characters"}},
        {"/output/probes/0/name", "a/b", "output.probes[0].name", {"must be 1 to 64 characters"}},
        {"/materials/1/name", "", "materials[1].name",
         {"\"\" is not allowed: must be a non-empty"}},
        {"/materials/2/name", "granite", "materials[2].name",
         {"\"granite\" is already used by materials[0]"}},
        {"/boundaries/3/name", "platen", "boundaries[3].name",
         {"\"platen\" is already used by boundaries[1]"}},
        {"/output/probes/0/name", "base", "output.probes[0].name",
         {"\"base\" is already used by boundaries[0]", "boundary and probe names"}},
        {"/output/probes/1/name", "centre", "output.probes[1].name",
         {"\"centre\" is already used by output.probes[0]"}},
    });
    // clang-format on
    SECTION("the longest names are accepted") {
        json model = with(base, "/name", std::string(128, 'a'));
        model["boundaries"][0]["name"] = std::string(64, 'b');
        CHECK_NOTHROW(dlsm::parse_model_config(model));
    }
}

TEST_CASE("lists: lengths, repeats and emptiness", "[model_config][errors]") {
    const json base = maximal_model();
    // clang-format off
    require_errors(base, {
        {"/solver/gravity", json::array({0, -9.81}), "solver.gravity",
         {"[0,-9.81] has 2 entries: must be an array of 3 numbers (m/s^2)"}},
        {"/initial/0/velocity", json::array({0, 0, 0, 0}), "initial[0].velocity",
         {"has 4 entries: must be an array of 3 numbers (m/s)"}},
        {"/boundaries/1/region/min", json::array({0, 0, 0, 0}), "boundaries[1].region.min",
         {"has 4 entries: must be an array of 3 numbers (m)"}},
        {"/domain/macro_strain", json::array({0, 0, 0, 0, 0}), "domain.macro_strain",
         {"has 5 entries: must be an array of 6 numbers"}},
        {"/domain/periodic", json::array({true, false}), "domain.periodic",
         {"has 2 entries: must be an array of 3 booleans"}},
        {"/boundaries/3/history/value", json::array({0, 1e6}), "boundaries[3].history.value",
         {"[0,1000000.0] has 2 entries: must have as many as \"t\" (3)"}},
        {"/boundaries/3/history/t", json::array(), "boundaries[3].history.t",
         {"[] is not allowed: must have at least 1 entry"}},
        {"/boundaries/0/components", json::array(), "boundaries[0].components",
         {"[] is not allowed: must name at least one of \"x\", \"y\", \"z\""}},
        {"/boundaries/1/components", json::array({"x", "x"}), "boundaries[1].components[1]",
         {"\"x\" is listed twice"}},
        {"/output/fields", json::array(), "output.fields",
         {"[] is not allowed: must name at least one of \"displacement\""}},
        {"/output/fields", json::array({"damage", "strain", "damage"}), "output.fields[2]",
         {"\"damage\" is listed twice"}},
        {"/materials", json::array(), "materials",
         {"[] is not allowed: at least 1 material is required"}},
    });
    // clang-format on
}

TEST_CASE("normals, histories and the periodic box", "[model_config][errors]") {
    const json base = maximal_model();
    // clang-format off
    require_errors(base, {
        {"/boundaries/2/normal", json::array({0, 0, 0}), "boundaries[2].normal",
         {"[0,0,0] is not allowed: must be non-zero"}},
        {"/boundaries/5/normal", json::array({0.0, -0.0, 0}), "boundaries[5].normal",
         {"is not allowed: must be non-zero"}},
        {"/boundaries/3/history/t", json::array({0, 0.001, 0.001}), "boundaries[3].history.t[2]",
         {"0.001 is not allowed: must be > t[1] = 0.001 (s)"}},
        {"/boundaries/3/history/t", json::array({0, 0.002, 0.001}), "boundaries[3].history.t[2]",
         {"0.001 is not allowed: must be > t[1] = 0.002 (s)"}},
    });
    // clang-format on
    SECTION("periodic without a box") {
        json model = without(base, "/domain/box_min");
        model["domain"].erase("box_max");
        require_error(model, "domain.box_min", {"is required when a direction is periodic"});
    }
    SECTION("half a box without periodicity") {
        json model = without(base, "/domain/box_max");
        model["domain"]["periodic"] = {false, false, false};
        model["domain"].erase("macro_strain");
        require_error(model, "domain.box_max", {"is required together with box_min"});
    }
    SECTION("macro_strain without periodicity") {
        require_error(with(base, "/domain/periodic", {false, false, false}), "domain.macro_strain",
                      {"is only allowed when some direction is periodic"});
    }
    SECTION("the box is checked along periodic directions only") {
        json model = with(base, "/domain/box_max", {0.1, 0, 0});
        CHECK_NOTHROW(dlsm::parse_model_config(model));
        model["domain"]["periodic"] = {true, false, true};
        require_error(model, "domain.box_max[2]",
                      {"0 is not allowed: must be > box_min[2] = 0 (m)"});
    }
}

TEST_CASE("the first error in schema order is reported", "[model_config][errors]") {
    json model = minimal_model();
    model["lattice"]["spacing"] = -1;
    model["materials"][0]["youngs_modulus"] = -1;
    model["solver"]["steps"] = 0;
    require_error(model, "lattice.spacing", {"-1"});
    model["lattice"]["spacing"] = 1;
    require_error(model, "materials[0].youngs_modulus", {"-1"});
}

TEST_CASE("non-finite numbers are refused", "[model_config][errors]") {
    SECTION("in text: 1e400 overflows") {
        std::string text = minimal_model().dump();
        const std::string spacing = "\"spacing\":0.001";
        REQUIRE(text.find(spacing) != std::string::npos);
        text.replace(text.find(spacing), spacing.size(), "\"spacing\":1e400");
        require_text_error(text, "lattice.spacing", {"1e400 is not a finite number"});
    }
    SECTION("in text: inside an array") {
        const std::string text = with(minimal_model(), "/solver/gravity", {0, 0, 1}).dump();
        std::string bad = text;
        bad.replace(bad.find("[0,0,1]"), 7, "[0,0,-1e999]");
        require_text_error(bad, "solver.gravity[2]", {"-1e999 is not a finite number"});
    }
    SECTION("in a JSON value built in code") {
        require_error(with(minimal_model(), "/lattice/spacing", dlsm::kInfinity), "lattice.spacing",
                      {"not a finite number"});
        require_error(with(minimal_model(), "/materials/0/density", std::nan("")),
                      "materials[0].density", {"not a finite number"});
    }
}

TEST_CASE("text limits: size, depth, syntax and duplicate keys", "[model_config][errors]") {
    const std::string text = minimal_model().dump();
    SECTION("oversize text") {
        std::string big = text;
        big.resize(dlsm::kMaxConfigBytes + 1, ' ');
        require_text_error(big, "", {"longer than the limit of 4194304 bytes"});
        big.resize(dlsm::kMaxConfigBytes);
        CHECK_NOTHROW(dlsm::parse_model_config_text(big));
    }
    SECTION("too deep nesting") {
        // The root object is level 1, so `n` nested arrays inside it reach level n + 1.
        const auto nested = [&](int n) {
            return text.substr(0, text.size() - 1) + ",\"deep\":" + std::string(n, '[') +
                   std::string(n, ']') + "}";
        };
        require_text_error(nested(dlsm::kMaxConfigDepth), "",
                           {"nesting is deeper than the limit of 16 levels"});
        // At the limit the text parses; the schema then refuses the key.
        require_text_error(nested(dlsm::kMaxConfigDepth - 1), "deep", {"unknown key"});
    }
    SECTION("malformed JSON") {
        require_text_error("{\"format\": \"dlsm-model\",\n  \"version\": ,\n}", "",
                           {": malformed JSON: parse error at line 2, column", "(byte "});
        require_text_error("", "", {"malformed JSON:"});
        require_text_error(text + "x", "", {"malformed JSON:"});
    }
    SECTION("duplicate keys") {
        std::string dup = text;
        dup.replace(dup.find("\"steps\":100"), 11, "\"steps\":100,\"steps\":200");
        require_text_error(dup, "solver.steps", {"duplicate key"});
        const std::string in_array =
            with(minimal_model(), "/initial", json::parse(R"([{"region": {"shape": "all"},
                                                           "velocity": [1, 2, 3]},
                                                          {"region": {"shape": "all"}}])"))
                .dump();
        std::string dup2 = in_array;
        const std::string second = "{\"region\":{\"shape\":\"all\"}}]";
        dup2.replace(dup2.rfind(second), second.size(),
                     "{\"region\":{\"shape\":\"all\"},\"region\":{\"shape\":\"all\"}}]");
        require_text_error(dup2, "initial[1].region", {"duplicate key"});
    }
    SECTION("valid text parses") {
        CHECK(dlsm::parse_model_config_text(text).name == "tension-bar");
    }
}

TEST_CASE("load_model_config reads a file", "[model_config]") {
    const std::filesystem::path dir = std::filesystem::temp_directory_path() /
                                      ("dlsm_test_model_config_" + std::to_string(::getpid()));
    std::filesystem::create_directories(dir);
    const auto write = [&](const std::string& name, const std::string& text) {
        std::ofstream(dir / name) << text;
        return dir / name;
    };
    SECTION("a valid file") {
        const auto path = write("model.json", maximal_model().dump(2));
        CHECK(dlsm::to_json(dlsm::load_model_config(path)) ==
              dlsm::to_json(dlsm::parse_model_config(maximal_model())));
    }
    SECTION("a missing file") {
        const auto path = dir / "absent.json";
        try {
            (void)dlsm::load_model_config(path);
            FAIL("no error");
        } catch (const dlsm::ConfigError&) {
            FAIL("a missing file is an I/O error");
        } catch (const dlsm::Error& e) {
            CHECK(e.code() == dlsm::ErrorCode::Io);
            CHECK_THAT(e.what(), Contains(path.string()));
        }
    }
    SECTION("a directory") {
        try {
            (void)dlsm::load_model_config(dir);
            FAIL("no error");
        } catch (const dlsm::Error& e) {
            CHECK(e.code() == dlsm::ErrorCode::Io);
            CHECK_THAT(e.what(), Contains(dir.string()));
            CHECK_THAT(e.what(), Contains("is a directory"));
        }
    }
    SECTION("an invalid file: the ConfigError does not name the file") {
        const auto path = write("bad.json", with(minimal_model(), "/lattice/spacing", -1).dump());
        try {
            (void)dlsm::load_model_config(path);
            FAIL("no error");
        } catch (const dlsm::ConfigError& e) {
            CHECK(e.path() == "lattice.spacing");
            CHECK(std::string(e.what()).find("bad.json") == std::string::npos);
        }
    }
    SECTION("an oversize file") {
        std::string big = minimal_model().dump();
        big.resize(dlsm::kMaxConfigBytes + 100, ' ');
        const auto path = write("big.json", big);
        require_thrown([&] { (void)dlsm::load_model_config(path); }, "", {"longer than the limit"});
    }
    std::filesystem::remove_all(dir);
}

TEST_CASE("total_steps", "[model_config]") {
    dlsm::SolverConfig s;
    s.steps = 7;
    CHECK(dlsm::total_steps(s, 1.0) == 7);
    s.steps.reset();
    s.duration = 1.05;
    CHECK(dlsm::total_steps(s, 0.1) == 11);
    // 0.1 × 3 / 0.1 = 3.0000000000000004: a whole number of steps up to rounding.
    s.duration = 0.1 * 3;
    CHECK(dlsm::total_steps(s, 0.1) == 3);
    s.duration = 1e-3;
    CHECK(dlsm::total_steps(s, 1e-6) == 1000);
    s.duration = 1e-12; // shorter than one step
    CHECK(dlsm::total_steps(s, 1.0) == 1);
    s.duration = 1e10;
    CHECK_THROWS_AS(dlsm::total_steps(s, 1e-12), dlsm::ConfigError);
    CHECK_THROWS_AS(dlsm::total_steps(s, 0.0), dlsm::Error);
}

// Found by tests/fuzz (fuzz_model_json, fuzz_config_json): an error quoted an untrusted key or
// JSON token in full, so a model.json with a 1 MB key gave a 1 MB message, which the daemon
// then carries in the job's state (events, status replies). Messages quote untrusted text
// shortened; short keys keep their exact path.
TEST_CASE("errors about huge keys and tokens are short", "[model_config][errors][fuzz]") {
    const std::string huge(100000, 'k');
    const auto short_error = [](const std::string& text) {
        try {
            (void)dlsm::parse_model_config_text(text);
        } catch (const dlsm::ConfigError& e) {
            INFO("error: " << std::string(e.what()).substr(0, 300));
            CHECK(std::string(e.what()).size() < 1000);
            CHECK(e.path().size() < 200);
            return std::string(e.what());
        }
        FAIL("no ConfigError");
        return std::string();
    };
    SECTION("an unknown key") {
        const std::string m = short_error(with(minimal_model(), "/solver/" + huge, 1).dump());
        CHECK_THAT(m, Contains("solver.kkkk"));
        CHECK_THAT(m, Contains("unknown key"));
        require_error(with(minimal_model(), "/solver/extra", 1), "solver.extra", {"unknown key"});
    }
    SECTION("a duplicate key") {
        const std::string m = short_error("{\"" + huge + "\": 1, \"" + huge + "\": 2}");
        CHECK_THAT(m, Contains("duplicate key"));
    }
    SECTION("a malformed token") {
        const std::string m = short_error("{\"" + huge + "\x01\": 1}");
        CHECK_THAT(m, Contains("malformed JSON"));
    }
}
