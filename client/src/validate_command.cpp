// `dlsm validate MODEL_DIR [--json]`: loads and validates a model folder (load_model), runs the
// solver's set-up checks on it (physics::preflight: micro parameters, boundaries, the stable
// time step against solver.dt, the number of steps) and prints a summary, or the error. Exit
// code 0 when valid, 2 when the model is invalid (or dlsm-solve would refuse it), 1 when it
// cannot be read for another reason (exit_code() in cli_support.hpp).
#include <iostream>
#include <memory>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "builders/common.hpp"
#include "cli_support.hpp"
#include "commands.hpp"
#include "dlsm/model/model_data.hpp"
#include "dlsm/physics/preflight.hpp"

namespace dlsm::client {

namespace {

struct ValidateOptions {
    std::filesystem::path dir;
    bool json = false;
};

nlohmann::json summary_json(const Model& model, const physics::PreflightReport& run) {
    const ModelConfig& c = model.config;
    nlohmann::json j;
    j["valid"] = true;
    j["model"] = model.dir.string();
    j["name"] = c.name;
    j["description"] = c.description;
    j["particles"] = model.data.particles.size();
    j["bonds"] = model.data.bonds.size();
    j["lattice"] = {{"type", to_string(c.lattice.type)}, {"spacing", c.lattice.spacing}};
    nlohmann::json materials = nlohmann::json::array();
    for (const MaterialConfig& m : c.materials) {
        materials.push_back({{"name", m.name},
                             {"youngs_modulus", m.youngs_modulus},
                             {"poisson_ratio", m.poisson_ratio},
                             {"density", m.density},
                             {"law", to_string(m.normal.type)}});
    }
    j["materials"] = materials;
    nlohmann::json boundaries = nlohmann::json::array();
    for (const BoundaryConfig& b : c.boundaries)
        boundaries.push_back({{"name", b.name}, {"type", to_string(b.type)}});
    j["boundaries"] = boundaries;
    nlohmann::json probes = nlohmann::json::array();
    for (const ProbeConfig& p : c.output.probes)
        probes.push_back(p.name);
    j["probes"] = probes;
    if (c.solver.steps)
        j["steps"] = *c.solver.steps;
    if (c.solver.duration)
        j["duration"] = *c.solver.duration;
    if (c.solver.dt)
        j["dt"] = *c.solver.dt;
    // SC-18 closed form; for other lattices an estimate (the solver measures the limit).
    j["dt_critical_estimate"] = builders::critical_dt_estimate(c);
    j["steps_estimate"] = builders::steps_estimate(c);
    // What dlsm-solve will use (its set-up, run serially).
    j["dt_critical"] = run.time_step.critical;
    j["dt_used"] = run.time_step.dt;
    j["steps_total"] = run.steps;
    return j;
}

void print_summary(const Model& model, const physics::PreflightReport& checked) {
    const ModelConfig& c = model.config;
    std::string materials;
    for (const MaterialConfig& m : c.materials) {
        materials +=
            fmt::format("{}{} (E {}, nu {:g}, rho {:g} kg/m^3, {})", materials.empty() ? "" : ", ",
                        m.name, builders::quantity(m.youngs_modulus, "Pa"), m.poisson_ratio,
                        m.density, to_string(m.normal.type));
    }
    std::string boundaries;
    for (const BoundaryConfig& b : c.boundaries)
        boundaries +=
            fmt::format("{}{} ({})", boundaries.empty() ? "" : ", ", b.name, to_string(b.type));
    std::string probes;
    for (const ProbeConfig& p : c.output.probes)
        probes += (probes.empty() ? "" : ", ") + p.name;
    std::string run = c.solver.steps ? fmt::format("{} steps", *c.solver.steps)
                                     : "duration " + builders::quantity(*c.solver.duration, "s");
    if (c.solver.dt)
        run += ", dt " + builders::quantity(*c.solver.dt, "s");
    std::cout << fmt::format("{}: valid model '{}'\n", model.dir.string(), c.name);
    if (!c.description.empty())
        std::cout << fmt::format("  description: {}\n", c.description);
    std::cout << fmt::format("  particles:   {}\n  bonds:       {}\n", model.data.particles.size(),
                             model.data.bonds.size())
              << fmt::format("  lattice:     {}, spacing {}\n", to_string(c.lattice.type),
                             builders::quantity(c.lattice.spacing, "m"))
              << fmt::format("  materials:   {}\n", materials)
              << fmt::format("  boundaries:  {}\n", boundaries.empty() ? "none" : boundaries)
              << fmt::format("  probes:      {}\n", probes.empty() ? "none" : probes)
              << fmt::format("  run:         {} ({} steps at dt {}; dt_crit {}, {})\n", run,
                             checked.steps, builders::quantity(checked.time_step.dt, "s"),
                             builders::quantity(checked.time_step.critical, "s"),
                             checked.time_step.source);
}

void run_validate(const ValidateOptions& o) {
    Model model;
    physics::PreflightReport checked;
    try {
        model = load_model(o.dir);
        checked = physics::preflight(model.config, model.data);
    } catch (const Error& e) {
        const std::string what = e.what();
        const std::string message =
            what.starts_with(o.dir.string()) ? what : o.dir.string() + ": " + what;
        if (!o.json)
            throw Error(e.code(), message);
        nlohmann::json j;
        j["valid"] = false;
        j["model"] = o.dir.string();
        j["error"] = {{"code", to_string(e.code())}, {"message", message}};
        std::cout << j.dump(2) << "\n";
        throw CommandExit(exit_code(e.code()));
    }
    if (o.json) {
        std::cout << summary_json(model, checked).dump(2) << "\n";
    } else {
        print_summary(model, checked);
    }
}

} // namespace

void add_validate_command(CLI::App& app) {
    auto o = std::make_shared<ValidateOptions>();
    CLI::App* sub = app.add_subcommand(
        "validate", "Load a model folder (model.json + particles.h5), check it completely and "
                    "print a summary; exit code 2 if it is invalid");
    sub->add_option("MODEL_DIR", o->dir, "the model folder")
        ->required()
        ->check(CLI::ExistingDirectory);
    sub->add_flag("--json", o->json,
                  "print a JSON object: {\"valid\": true, ...} or {\"valid\": false, \"error\": "
                  "{\"code\", \"message\"}}");
    sub->callback([o] { run_validate(*o); });
}

} // namespace dlsm::client
