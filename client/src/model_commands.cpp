// `dlsm model <builder> [options] -o OUT_DIR [--force]`: the preprocessor. Each builder's
// options are wired here to the options struct of its builder function (client/src/builders/),
// which does the work; this file only parses, applies the --small presets, refuses to
// overwrite a non-empty folder without --force, writes the folder (save_model) and prints a
// summary.
#include <fstream>
#include <iostream>
#include <iterator>
#include <map>
#include <memory>

#include <fmt/format.h>

#include "builders/blast_tunnel.hpp"
#include "builders/box.hpp"
#include "builders/brazilian_disc.hpp"
#include "builders/tbm_cutter.hpp"
#include "builders/uniaxial_image.hpp"
#include "cli_support.hpp"
#include "commands.hpp"
#include "dlsm/model/model_config.hpp"
#include "dlsm/model/model_data.hpp"

namespace dlsm::client {

namespace {

using namespace dlsm::builders;

// Options every builder has.
struct CommonOptions {
    std::filesystem::path out;
    bool force = false;
    std::optional<std::string> name;
    Resolution resolution;
    bool small = false;
    RunControl run;
};

// The model.json enumerations (kLawTypes, kLatticeTypes, ...) come from model_config.hpp.
const std::map<std::string, UniaxialLoad> kLoads{{"none", UniaxialLoad::None},
                                                 {"tension", UniaxialLoad::Tension},
                                                 {"compression", UniaxialLoad::Compression}};
const std::map<std::string, UniaxialLoad> kImageLoads{{"tension", UniaxialLoad::Tension},
                                                      {"compression", UniaxialLoad::Compression}};
const std::map<std::string, PlatenGrip> kGrips{{"sliding", PlatenGrip::Sliding},
                                               {"clamped", PlatenGrip::Clamped}};
const std::map<std::string, bool> kYFaces{{"fixed", true}, {"free", false}};
const std::map<std::string, bool> kLeftFaces{{"viscous", true}, {"free", false}};

// "--size X Y Z"-style option: three numbers into a Vec3 (each checked > 0).
CLI::Option* add_vec3(CLI::App* sub, const std::string& name, Vec3& target,
                      const std::string& description) {
    return sub
        ->add_option_function<std::vector<double>>(
            name,
            [&target](const std::vector<double>& v) {
                target = {v[0], v[1], v[2]};
            },
            description + " (default " +
                fmt::format("{:g} {:g} {:g}", target[0], target[1], target[2]) + ")")
        ->expected(3)
        ->check(above(0));
}

void add_common_options(CLI::App* sub, CommonOptions& c, const std::string& default_name) {
    sub->add_option("-o,--output", c.out, "output model folder (created if missing)")->required();
    sub->add_flag("--force", c.force,
                  "overwrite model.json and particles.h5 in a non-empty output folder");
    add_optional(*sub, "--name", c.name, "model name (default \"" + default_name + "\")");
}

// --scale / --spacing / --particles / --small, mutually exclusive.
void add_resolution_options(CLI::App* sub, CommonOptions& c, const std::string& paper,
                            const std::string& small) {
    auto* scale = add_optional(*sub, "--scale", c.resolution.scale,
                               "resolution relative to the paper: spacing = paper spacing / S "
                               "(1 = the paper's model: " +
                                   paper + "; 0.5 = twice as coarse)")
                      ->check(above(0));
    auto* spacing = add_optional(*sub, "--spacing", c.resolution.spacing,
                                 "particle spacing d (m), instead of --scale")
                        ->check(above(0));
    auto* particles = add_optional(*sub, "--particles", c.resolution.particles,
                                   "target particle count: the spacing whose count is nearest")
                          ->check(integer_at_least(1));
    auto* small_flag =
        sub->add_flag("--small", c.small, "a small version that runs in seconds: " + small);
    scale->excludes(spacing)->excludes(particles)->excludes(small_flag);
    spacing->excludes(particles)->excludes(small_flag);
    particles->excludes(small_flag);
}

void add_run_options(CLI::App* sub, RunControl& run, const std::string& default_duration,
                     const std::string& default_dt = "the solver's dt_safety x stable limit") {
    auto* steps =
        add_optional(*sub, "--steps", run.steps, "number of steps (instead of --duration)")
            ->check(integer_at_least(1));
    auto* duration = add_optional(*sub, "--duration", run.duration,
                                  "simulated time (s; default " + default_duration + ")")
                         ->check(above(0));
    steps->excludes(duration);
    add_optional(*sub, "--dt", run.dt,
                 "time step (s; default " + default_dt + "); refused above the SC-18 stable limit")
        ->check(above(0));
    sub->add_option("--frames", run.frames,
                    "field frames written over the run (0: first and last only)")
        ->check(at_least(0))
        ->capture_default_str();
    sub->add_option("--shear-form", run.shear,
                    "shear spring force: energy (conservative) or pairwise (seed eq. 5)")
        ->transform(choice(kShearForms))
        ->default_str("energy");
    sub->add_option("--damping", run.damping, "damping: none, local (quasi-static) or viscous")
        ->transform(choice(kDampingTypes))
        ->default_str("none");
    sub->add_option("--damping-alpha", run.damping_alpha, "local damping coefficient, [0, 1)")
        ->check(in_range(0.0, 0.999999))
        ->capture_default_str();
    sub->add_option("--damping-c", run.damping_c, "viscous damping coefficient (1/s)")
        ->check(at_least(0))
        ->capture_default_str();
}

void add_material_options(CLI::App* sub, MaterialSpec& m, const std::string& u_ult_default) {
    sub->add_option("-E,--youngs-modulus", m.youngs_modulus, "Young's modulus (Pa)")
        ->check(above(0))
        ->capture_default_str();
    sub->add_option("--nu,--poisson-ratio", m.poisson_ratio, "Poisson's ratio (<= 0.25)")
        ->check(in_range(-0.999999, 0.499999))
        ->capture_default_str();
    sub->add_option("--rho,--density", m.density, "density (kg/m^3)")
        ->check(above(0))
        ->capture_default_str();
    sub->add_option("--law", m.law, "bond law: elastic, brittle, bilinear, trilinear, nonlinear")
        ->transform(choice(kLawTypes))
        ->default_str(to_string(m.law));
    add_optional(*sub, "--u-ult", m.u_ult,
                 "ultimate bond deformation u* (m); default " + u_ult_default)
        ->check(above(0));
    sub->add_option("--delta1", m.delta1, "bilinear/trilinear/nonlinear: hardening point / u*")
        ->check(in_range(0.0, 1.0))
        ->capture_default_str();
    sub->add_option("--delta2", m.delta2, "trilinear/nonlinear: softening point / u*")
        ->check(in_range(0.0, 1.0))
        ->capture_default_str();
    sub->add_option("--k-red", m.k_red, "trilinear/nonlinear: secant stiffness at delta2 / k0")
        ->check(in_range(0.0, 1.0))
        ->capture_default_str();
    sub->add_option("--beta", m.beta, "nonlinear: blend factor")
        ->check(in_range(0.0, 1.0))
        ->capture_default_str();
    sub->add_option("--friction", m.friction, "Coulomb friction coefficient of contacts")
        ->check(at_least(0))
        ->capture_default_str();
}

// Checks the output folder, builds, writes and reports.
void write_model(const CommonOptions& c, const std::function<BuiltModel()>& build) {
    check_output_dir(c.out, c.force, "--output");
    BuiltModel model;
    try {
        model = build();
    } catch (const ConfigError& e) {
        if (e.path() != "name")
            throw;
        const std::string what = e.what();
        throw UsageError("--name" + what.substr(what.find(':')));
    }
    save_model(c.out, model.config, model.data);
    const ModelConfig& cfg = model.config;
    std::cout << fmt::format(
        "{}: model '{}' written: {}, {}, {}, {} spacing {}\n", c.out.string(), cfg.name,
        count(std::int64_t(model.data.particles.size()), "particle", "particles"),
        count(std::int64_t(model.data.bonds.size()), "bond", "bonds"),
        count(std::int64_t(cfg.materials.size()), "material", "materials"),
        to_string(cfg.lattice.type), quantity(cfg.lattice.spacing, "m"));
    for (const std::string& note : model.notes)
        std::cout << "  " << note << "\n";
    const std::int64_t steps = steps_estimate(cfg);
    const std::string run = cfg.solver.steps ? fmt::format("{} steps", *cfg.solver.steps)
                                             : "duration " + quantity(*cfg.solver.duration, "s");
    std::cout << fmt::format(
        "  run: {}, dt {}{} (about {} steps, {:.3g} particle-steps); "
        "frames every {} steps\n",
        run, quantity(dt_estimate(cfg), "s"), cfg.solver.dt ? "" : " (solver's, estimated)", steps,
        static_cast<double>(steps) * static_cast<double>(model.data.particles.size()),
        cfg.output.frame_interval);
}

// Fills the builder's name and resolution from the common options.
template <class Options> void apply_common(Options& o, const CommonOptions& c) {
    if (c.name)
        o.name = *c.name;
    o.resolution = c.resolution;
    o.run = c.run;
}

// ---------------------------------------------------------------------------------------------
void add_box(CLI::App& model) {
    struct State {
        CommonOptions common;
        BoxOptions box;
        std::vector<std::string> material_boxes;
        std::vector<std::int64_t> cells;
    };
    auto s = std::make_shared<State>();
    CLI::App* sub = model.add_subcommand(
        "box", "A rectangular block (default: a 10 x 10 x 40 mm brittle bar in uniaxial tension "
               "that breaks within its default run)");
    add_common_options(sub, s->common, "box");
    auto* size = add_vec3(sub, "--size", s->box.size, "block size X Y Z (m)");
    sub->add_option("--cells", s->cells, "lattice planes NX NY NZ (each >= 2), instead of --size")
        ->expected(3)
        ->check(integer_at_least(2))
        ->excludes(size);
    add_resolution_options(sub, s->common, "spacing 1 mm", "the default bar (4,000 particles)");
    sub->add_option("--lattice", s->box.lattice, "sc18, fcc12 or random (jittered cubic)")
        ->transform(choice(kLatticeTypes))
        ->default_str("sc18");
    sub->add_option("--seed", s->box.seed, "random lattice: generator seed")->capture_default_str();
    add_material_options(sub, s->box.material, "tensile strength x d / E");
    sub->add_option("--tensile-strength", s->box.tensile_strength,
                    "tensile strength (Pa) giving the default u* = strength x d / E")
        ->check(above(0))
        ->capture_default_str();
    sub->add_option("--material-box", s->material_boxes,
                    "a block of a second material, repeatable: "
                    "\"xmin,ymin,zmin,xmax,ymax,zmax[:E[:nu[:rho[:u_ult]]]]\" (m, Pa, 1, kg/m^3, "
                    "m; empty fields keep the base material's values)");
    sub->add_option("--load", s->box.load,
                    "none, tension or compression: platen 'top' (z+) moving, 'bottom' held in z")
        ->transform(choice(kLoads))
        ->default_str("tension");
    sub->add_option("--strain-rate", s->box.strain_rate, "nominal strain rate of the load (1/s)")
        ->check(above(0))
        ->capture_default_str();
    sub->add_option("--grip", s->box.grip,
                    "platens: sliding (z prescribed) or clamped (x, y, z prescribed)")
        ->transform(choice(kGrips))
        ->default_str("sliding");
    add_run_options(sub, s->common.run,
                    "tension 2x, compression 12x the failure strain u*/d over the strain rate");
    sub->callback([s] {
        BoxOptions o = s->box;
        apply_common(o, s->common);
        if (s->common.small)
            o.resolution.scale = kBoxSmallScale;
        if (!s->cells.empty())
            o.cells = std::array<std::int64_t, 3>{s->cells[0], s->cells[1], s->cells[2]};
        for (const std::string& text : s->material_boxes)
            o.material_boxes.push_back(parse_material_box(text));
        write_model(s->common, [&] { return build_box(o); });
    });
}

void add_brazilian_disc(CLI::App& model) {
    struct State {
        CommonOptions common;
        BrazilianDiscOptions disc;
    };
    auto s = std::make_shared<State>();
    CLI::App* sub = model.add_subcommand(
        "brazilian-disc", "The paper's Brazilian disc (D = 50 mm, t = 10 mm, E = 36 GPa, nu = "
                          "0.2): diametral compression by two flat platens; top_stress in the "
                          "history is the indirect tensile stress 2P/(pi D t)");
    add_common_options(sub, s->common, "brazilian-disc");
    add_resolution_options(sub, s->common, "d = 0.5 mm, 156,900 particles",
                           "the paper's model A, 2,445 particles");
    sub->add_option("--diameter", s->disc.diameter, "disc diameter D (m)")
        ->check(above(0))
        ->capture_default_str();
    sub->add_option("--thickness", s->disc.thickness, "disc thickness t along y (m)")
        ->check(above(0))
        ->capture_default_str();
    add_material_options(sub, s->disc.material, "tensile strength x d / E");
    sub->add_option("--tensile-strength", s->disc.tensile_strength,
                    "tensile strength (Pa) giving the default u* = strength x d / E")
        ->check(above(0))
        ->capture_default_str();
    sub->add_option("--platen-velocity", s->disc.platen_velocity,
                    "speed of each platen towards the centre (m/s; 2v/D = 1/s, quasi-static)")
        ->check(above(0))
        ->capture_default_str();
    sub->add_option("--platen-width", s->disc.platen_width,
                    "each platen takes the rows from the pole down to the first row this wide (m)")
        ->check(above(0))
        ->capture_default_str();
    add_run_options(sub, s->common.run, "5x the failure strain u*/d over 2v/D, ~1.4 ms");
    sub->callback([s] {
        BrazilianDiscOptions o = s->disc;
        apply_common(o, s->common);
        if (s->common.small)
            o.resolution.particles = kDiscSmallParticles;
        write_model(s->common, [&] { return build_brazilian_disc(o); });
    });
}

void add_tbm_cutter(CLI::App& model) {
    struct State {
        CommonOptions common;
        TbmCutterOptions tbm;
    };
    auto s = std::make_shared<State>();
    CLI::App* sub = model.add_subcommand(
        "tbm-cutter",
        "The paper's TBM cutter benchmark: slab 400 x 5 x 200 mm, 1 mm particles (400,000), "
        "E = 40 GPa, nu = 0.25, brittle; 100 m/s on a 12 mm strip for 10 ms, dt = 1e-7 s. "
        "The paper's u* = 1.3e-4 m means a 5.2 GPa strength: the default is 1.3e-6 m (52 MPa)");
    add_common_options(sub, s->common, "tbm-cutter");
    add_resolution_options(sub, s->common, "d = 1 mm, 400,000 particles",
                           "d = 5 mm (6,400 particles), 1 ms");
    add_vec3(sub, "--size", s->tbm.size, "slab size X Y Z (m)");
    add_material_options(sub, s->tbm.material,
                         "1.3e-6 m x d / 1 mm (52 MPa; the paper prints 1.3e-4 m, i.e. 5.2 GPa)");
    sub->add_option("--cutter-width", s->tbm.cutter_width, "width of the loaded strip (m)")
        ->check(above(0))
        ->capture_default_str();
    sub->add_option("--cutter-velocity", s->tbm.cutter_velocity, "downward cutter speed (m/s)")
        ->check(above(0))
        ->capture_default_str();
    sub->add_option("--load-time", s->tbm.load_time,
                    "the cutter moves until this time, then holds (s)")
        ->check(above(0))
        ->capture_default_str();
    sub->add_option("--y-faces", s->tbm.fix_y_faces,
                    "the two y faces: fixed in y (the paper: all faces but the top) or free")
        ->transform(choice(kYFaces))
        ->default_str("fixed");
    add_run_options(sub, s->common.run, "10 ms; --small: 1 ms",
                    "1e-7 s x d / 1 mm, the paper's 0.43 of the stable limit");
    sub->callback([s] {
        TbmCutterOptions o = s->tbm;
        apply_common(o, s->common);
        if (s->common.small) {
            o.resolution.scale = kTbmSmallScale;
            if (!o.run.duration && !o.run.steps)
                o.run.duration = kTbmSmallDuration;
        }
        write_model(s->common, [&] { return build_tbm_cutter(o); });
    });
}

void add_uniaxial_image(CLI::App& model) {
    struct State {
        CommonOptions common;
        UniaxialImageOptions image;
        std::optional<std::string> minerals;
        std::optional<std::filesystem::path> minerals_file;
        std::optional<double> velocity;
    };
    auto s = std::make_shared<State>();
    CLI::App* sub = model.add_subcommand(
        "uniaxial-image",
        "A uniaxial tension/compression specimen from a grey-scale image (PGM or PNG) of a rock "
        "section: 1 mm wide, 5 um particles, grey levels mapped to minerals; bonds between "
        "minerals are ten times weaker (u* 2e-4 um vs 2e-3 um)");
    add_common_options(sub, s->common, "uniaxial-image");
    sub->add_option("-i,--image", s->image.image, "the image: PGM (P2, P5) or PNG")
        ->required()
        ->check(CLI::ExistingFile);
    add_resolution_options(sub, s->common, "d = 5 um, 200 x 200 x 5 for a square image",
                           "d = 50 um (2,000 particles), platens at 20 mm/s");
    sub->add_option("--width", s->image.width, "physical width of the image (m)")
        ->check(above(0))
        ->capture_default_str();
    add_optional(*sub, "--thickness", s->image.thickness,
                 "specimen thickness along y (m; default 5 particle layers)")
        ->check(above(0));
    auto* minerals = add_optional(*sub, "--minerals", s->minerals,
                                  "grey levels to minerals: \"LO-HI:name[:E[:nu[:rho[:u_ult]]]],"
                                  "...\" covering 0-255 (default \"0-127:dark,128-255:light\")");
    add_optional(*sub, "--minerals-file", s->minerals_file,
                 "the mineral table as JSON: [{\"grey\": [lo, hi], \"name\": ..., "
                 "\"youngs_modulus\", \"poisson_ratio\", \"density\", \"u_ult\"}, ...]")
        ->check(CLI::ExistingFile)
        ->excludes(minerals);
    sub->add_option("-E,--youngs-modulus", s->image.youngs_modulus,
                    "Young's modulus of a mineral without its own (Pa)")
        ->check(above(0))
        ->capture_default_str();
    sub->add_option("--nu,--poisson-ratio", s->image.poisson_ratio,
                    "Poisson's ratio of a mineral without its own (<= 0.25)")
        ->check(in_range(-0.999999, 0.25))
        ->capture_default_str();
    sub->add_option("--rho,--density", s->image.density,
                    "density of a mineral without its own (kg/m^3)")
        ->check(above(0))
        ->capture_default_str();
    add_optional(*sub, "--u-ult", s->image.u_ult,
                 "u* of bonds within a mineral (m; default 2e-9 x d / 5 um)")
        ->check(above(0));
    add_optional(*sub, "--interface-u-ult", s->image.interface_u_ult,
                 "u* of bonds between two minerals (m; default 2e-10 x d / 5 um)")
        ->check(above(0));
    sub->add_option("--load", s->image.load, "tension or compression")
        ->transform(choice(kImageLoads))
        ->default_str("tension");
    add_optional(*sub, "--velocity", s->velocity,
                 "speed of each platen (m/s; default 1e-5, the paper's 0.01 mm/s)")
        ->check(above(0));
    sub->add_option("--grip", s->image.grip,
                    "platens: sliding (z prescribed) or clamped (x, y, z prescribed)")
        ->transform(choice(kGrips))
        ->default_str("sliding");
    add_run_options(sub, s->common.run,
                    "tension 3x, compression 12x the failure strain u*/d over 2v/L");
    sub->callback([s] {
        UniaxialImageOptions o = s->image;
        apply_common(o, s->common);
        if (s->velocity)
            o.platen_velocity = *s->velocity;
        if (s->common.small) {
            o.resolution.scale = kImageSmallScale;
            if (!s->velocity)
                o.platen_velocity = kImageSmallVelocity;
        }
        if (s->minerals)
            o.minerals = parse_minerals(*s->minerals);
        if (s->minerals_file) {
            std::ifstream in(*s->minerals_file);
            if (!in) {
                throw Error(ErrorCode::Io,
                            s->minerals_file->string() + ": cannot open the minerals file");
            }
            const std::string text((std::istreambuf_iterator<char>(in)),
                                   std::istreambuf_iterator<char>());
            o.minerals = parse_minerals_json(text, s->minerals_file->string());
        }
        write_model(s->common, [&] { return build_uniaxial_image(o); });
    });
}

void add_blast_tunnel(CLI::App& model) {
    struct State {
        CommonOptions common;
        BlastTunnelOptions blast;
    };
    auto s = std::make_shared<State>();
    CLI::App* sub = model.add_subcommand(
        "blast-tunnel",
        "The paper's blast wave near a tunnel: block 50 x 50 x 2 m, 0.125 m particles "
        "(~2.5 M), E = 74 GPa, nu = 0.2, u* = 2.5e-5 m; triangular pulse on the left face "
        "(z 20-24 m); a weak layer of modulus ratio --weak-ratio; PPV probe 'ppv'");
    add_common_options(sub, s->common, "blast-tunnel");
    add_resolution_options(sub, s->common, "d = 0.125 m, ~2.53 M particles",
                           "d = 1 m (~4,900 particles)");
    add_vec3(sub, "--size", s->blast.size, "block size X Y Z (m; y is the thickness)");
    add_material_options(sub, s->blast.material, "2.5e-5 m x d / 0.125 m (14.8 MPa)");
    auto opt = [&](const std::string& name, double& target, const std::string& description) {
        return sub->add_option(name, target, description)->capture_default_str();
    };
    opt("--tunnel-diameter", s->blast.tunnel_diameter, "tunnel diameter (m)")->check(above(0));
    opt("--tunnel-x", s->blast.tunnel_x, "tunnel centre x (m)");
    opt("--tunnel-z", s->blast.tunnel_z, "tunnel centre z (m)");
    opt("--charge-zmin", s->blast.charge_zmin, "loaded band of the left face: from z (m)");
    opt("--charge-zmax", s->blast.charge_zmax, "loaded band of the left face: to z (m)");
    opt("--peak", s->blast.peak, "peak pressure P_max (Pa; the paper: 30.23e6 and 151.15e6)")
        ->check(above(0));
    opt("--rise", s->blast.rise, "rise time of the triangular pulse (s)")->check(above(0));
    opt("--pulse-duration", s->blast.pulse_duration, "total duration of the pulse (s)")
        ->check(above(0));
    opt("--weak-ratio", s->blast.weak_ratio,
        "Young's modulus of the weak layer over the rock's (the paper: 1.0, 0.5, 0.1, 0.01)")
        ->check(above(0));
    opt("--weak-x", s->blast.weak_x, "centre of the vertical weak layer (m)");
    opt("--weak-width", s->blast.weak_width, "width of the weak layer (m)")->check(above(0));
    opt("--probe-x", s->blast.probe_x, "detection point 'ppv': x (m)");
    opt("--probe-z", s->blast.probe_z, "detection point 'ppv': z (m)");
    sub->add_option("--left-face", s->blast.left_viscous,
                    "the left face outside the charge: viscous (non-reflecting) or free")
        ->transform(choice(kLeftFaces))
        ->default_str("viscous");
    add_run_options(sub, s->common.run, "8 ms: the pulse passes the probe and the tunnel");
    sub->callback([s] {
        BlastTunnelOptions o = s->blast;
        apply_common(o, s->common);
        if (s->common.small)
            o.resolution.scale = kBlastSmallScale;
        write_model(s->common, [&] { return build_blast_tunnel(o); });
    });
}

} // namespace

void add_model_commands(CLI::App& app) {
    CLI::App* model = app.add_subcommand(
        "model", "Build a model folder (model.json + particles.h5) with one of the builders");
    model->require_subcommand(1);
    add_box(*model);
    add_brazilian_disc(*model);
    add_tbm_cutter(*model);
    add_uniaxial_image(*model);
    add_blast_tunnel(*model);
}

} // namespace dlsm::client
