// Shared builder pieces (common.hpp).
#include "builders/common.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <iterator>
#include <limits>
#include <system_error>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "dlsm/base/error.hpp"

namespace dlsm::builders {

std::string num(double value) {
    std::array<char, 64> buf{};
    const auto r = std::to_chars(buf.data(), buf.data() + buf.size(), value);
    return std::string(buf.data(), r.ptr);
}

std::string g4(double value) {
    std::array<char, 64> buf{};
    const int n = std::snprintf(buf.data(), buf.size(), "%.4g", value);
    return std::string(buf.data(), static_cast<std::size_t>(std::max(n, 0)));
}

std::string quantity(double value, const char* unit) {
    // Units a person reads with a prefix (36 GPa, 556 µs, 1 mm, 39.6 mm/s); others (1/s, MPa
    // already scaled) as given.
    static constexpr const char* kPrefixed[] = {"Pa", "s", "m", "m/s", "J", "N", "W", "Hz"};
    const std::string u = unit;
    const bool prefixed =
        std::find(std::begin(kPrefixed), std::end(kPrefixed), u) != std::end(kPrefixed);
    const double a = std::fabs(value);
    if (!prefixed || !std::isfinite(value) || a == 0 || a >= 1e15 || a < 1e-12)
        return g4(value) + " " + unit;
    static constexpr const char* kNames[] = {"p", "n", "µ", "m", "", "k", "M", "G", "T"};
    int e = int(std::floor(std::log10(a) / 3.0));
    e = std::clamp(e, -4, 4);
    // (seconds and metres above the unit keep it: "1500 s", not "1.5 ks")
    if (e > 0 && (u == "s" || u == "m"))
        e = 0;
    double mantissa = value / std::pow(10.0, 3 * e);
    std::string text = fmt::format("{:.3g}", mantissa);
    if (text.find('e') != std::string::npos) // 999.96 rounds to 1e+03
        text = fmt::format("{:.0f}", mantissa);
    return text + " " + kNames[e + 4] + u;
}

std::string count(std::int64_t n, const char* singular, const char* plural) {
    return std::to_string(n) + " " + (n == 1 ? singular : plural);
}

void refuse(const std::string& message) {
    throw Error(ErrorCode::InvalidConfig, message);
}

std::vector<std::string> split(const std::string& text, char separator) {
    std::vector<std::string> out;
    std::size_t start = 0;
    for (;;) {
        const std::size_t end = text.find(separator, start);
        out.push_back(text.substr(start, end == std::string::npos ? end : end - start));
        if (end == std::string::npos)
            return out;
        start = end + 1;
    }
}

double parse_double(const std::string& text, const std::string& what) {
    std::size_t begin = text.find_first_not_of(" \t");
    std::size_t end = text.find_last_not_of(" \t");
    if (begin == std::string::npos)
        refuse(what + ": empty field, expected a number");
    const std::string field = text.substr(begin, end - begin + 1);
    double value = 0;
    const char* first = field.data();
    const char* last = field.data() + field.size();
    if (*first == '+')
        ++first;
    const auto r = std::from_chars(first, last, value);
    if (r.ec != std::errc() || r.ptr != last || !std::isfinite(value))
        refuse(what + ": \"" + field + "\" is not a finite number");
    return value;
}

double resolve_spacing(const Resolution& res, double paper_spacing,
                       const std::function<double(double)>& count) {
    const int given = res.scale.has_value() + res.spacing.has_value() + res.particles.has_value();
    if (given > 1)
        refuse("--scale, --spacing and --particles: give at most one of them");
    if (res.spacing) {
        if (!(std::isfinite(*res.spacing) && *res.spacing > 0))
            refuse("--spacing " + num(*res.spacing) + ": must be a length > 0 (m)");
        return *res.spacing;
    }
    if (res.scale) {
        if (!(std::isfinite(*res.scale) && *res.scale > 0))
            refuse("--scale " + num(*res.scale) + ": must be a number > 0");
        return paper_spacing / *res.scale;
    }
    if (!res.particles)
        return paper_spacing;
    const auto target = static_cast<double>(*res.particles);
    if (!(target >= 1))
        refuse("--particles " + std::to_string(*res.particles) + ": must be at least 1");
    // count() does not increase with d. Bracket the target: count(lo) ≥ target ≥ count(hi).
    const double guess = paper_spacing * std::cbrt(std::max(count(paper_spacing), 1.0) / target);
    double lo = guess, hi = guess;
    for (int k = 0; k < 200 && count(lo) < target; ++k)
        lo *= 0.5;
    if (count(lo) < target) {
        refuse("--particles " + std::to_string(*res.particles) +
               ": no spacing gives that many particles");
    }
    // Grow hi until the count drops to the target, or stops falling (the builder's minimum).
    for (int k = 0; k < 200 && count(hi) > target; ++k) {
        if (count(2 * hi) == count(hi) && count(4 * hi) == count(hi)) {
            refuse("--particles " + std::to_string(*res.particles) +
                   ": fewer than the smallest model this builder makes (" +
                   std::to_string(static_cast<long long>(count(hi))) + " particles)");
        }
        hi *= 2;
    }
    for (int k = 0; k < 200 && hi - lo > 1e-12 * hi; ++k) {
        const double mid = 0.5 * (lo + hi);
        (count(mid) >= target ? lo : hi) = mid;
    }
    // lo: count ≥ target, hi: count < target (or equal); take the nearer count, larger d on ties.
    return std::abs(count(hi) - target) <= std::abs(count(lo) - target) ? hi : lo;
}

MaterialConfig make_material(const MaterialSpec& spec, double u_ult) {
    auto positive = [](double v, const char* option, const char* unit) {
        if (!(std::isfinite(v) && v > 0))
            refuse(std::string(option) + " " + num(v) + ": must be > 0 (" + unit + ")");
    };
    positive(spec.youngs_modulus, "--youngs-modulus", "Pa");
    positive(spec.density, "--density", "kg/m^3");
    const double nu = spec.poisson_ratio;
    const bool breakable = spec.law != LawType::Elastic;
    const double nu_max = breakable ? kMaxPoissonBreakable : kMaxPoissonElastic;
    if (!(std::isfinite(nu) && nu > -1 && nu <= nu_max)) {
        refuse("--poisson-ratio " + num(nu) + ": a material with " +
               (breakable ? std::string("breakable bonds (law ") + to_string(spec.law) + ")"
                          : std::string("elastic bonds")) +
               " needs -1 < nu <= " + num(nu_max) +
               ": above 1/4 the shear spring is negative and a lattice with broken bonds, "
               "holes or free surfaces can be unstable");
    }
    if (!(std::isfinite(spec.friction) && spec.friction >= 0))
        refuse("--friction " + num(spec.friction) + ": must be >= 0");
    MaterialConfig m;
    m.name = spec.name;
    m.youngs_modulus = spec.youngs_modulus;
    m.poisson_ratio = nu;
    m.density = spec.density;
    m.friction = spec.friction;
    m.normal.type = spec.law;
    if (breakable) {
        positive(u_ult, "--u-ult", "m");
        m.normal.u_ult = u_ult;
    }
    switch (spec.law) {
    case LawType::Elastic:
    case LawType::Brittle:
        break;
    case LawType::Nonlinear:
        if (!(spec.beta > 0 && spec.beta <= 1))
            refuse("--beta " + num(spec.beta) + ": must be in (0, 1]");
        m.normal.beta = spec.beta;
        [[fallthrough]];
    case LawType::Trilinear:
        if (!(spec.delta2 > spec.delta1 && spec.delta2 < 1))
            refuse("--delta2 " + num(spec.delta2) + ": must be in (delta1 = " + num(spec.delta1) +
                   ", 1)");
        if (!(spec.k_red >= 0 && spec.k_red <= 1))
            refuse("--k-red " + num(spec.k_red) + ": must be in [0, 1]");
        m.normal.delta2 = spec.delta2;
        m.normal.k_red = spec.k_red;
        [[fallthrough]];
    case LawType::Bilinear:
        if (!(spec.delta1 > 0 && spec.delta1 < 1))
            refuse("--delta1 " + num(spec.delta1) + ": must be in (0, 1)");
        m.normal.delta1 = spec.delta1;
        break;
    }
    return m;
}

double resolve_u_ult(const MaterialSpec& spec, double u_paper, double d_paper, double d) {
    return spec.u_ult ? *spec.u_ult : u_paper * d / d_paper;
}

double critical_dt_sc18(const MaterialConfig& m, double spacing) {
    return spacing * std::sqrt(5 * m.density * (1 - 2 * m.poisson_ratio) / (3 * m.youngs_modulus));
}

double critical_dt_estimate(const ModelConfig& config) {
    double dt = std::numeric_limits<double>::infinity();
    for (const MaterialConfig& m : config.materials)
        dt = std::min(dt, critical_dt_sc18(m, config.lattice.spacing));
    return dt;
}

double dt_estimate(const ModelConfig& config) {
    return config.solver.dt ? *config.solver.dt
                            : config.solver.dt_safety * critical_dt_estimate(config);
}

std::int64_t steps_estimate(const ModelConfig& config) {
    return total_steps(config.solver, dt_estimate(config));
}

void apply_run_control(ModelConfig& config, const RunControl& run, double default_duration,
                       std::optional<double> default_dt) {
    SolverConfig& s = config.solver;
    if (run.steps && run.duration)
        refuse("--steps and --duration: give at most one of them");
    s.steps.reset();
    s.duration.reset();
    if (run.steps) {
        if (*run.steps < 1)
            refuse("--steps " + std::to_string(*run.steps) + ": must be at least 1");
        s.steps = run.steps;
    } else {
        const double duration = run.duration.value_or(default_duration);
        if (!(std::isfinite(duration) && duration > 0))
            refuse("--duration " + num(duration) + ": must be > 0 (s)");
        s.duration = duration;
    }
    s.dt = run.dt ? run.dt : default_dt;
    if (s.dt) {
        if (!(std::isfinite(*s.dt) && *s.dt > 0))
            refuse("--dt " + num(*s.dt) + ": must be > 0 (s)");
        if (config.lattice.type == LatticeType::SC18) {
            const double limit = critical_dt_estimate(config);
            if (*s.dt > limit) {
                refuse("--dt " + num(*s.dt) + " s is above the stable time step " + num(limit) +
                       " s of this lattice (SC-18, spacing " + num(config.lattice.spacing) +
                       " m: d*sqrt(5 rho (1 - 2 nu) / (3 E)) for the stiffest material); the "
                       "solver would refuse it");
            }
        }
    }
    s.shear = run.shear;
    s.damping = run.damping;
    if (run.damping == DampingType::Local) {
        if (!(run.damping_alpha >= 0 && run.damping_alpha < 1))
            refuse("--damping-alpha " + num(run.damping_alpha) + ": must be in [0, 1)");
        s.damping_alpha = run.damping_alpha;
    }
    if (run.damping == DampingType::Viscous) {
        if (!(std::isfinite(run.damping_c) && run.damping_c >= 0))
            refuse("--damping-c " + num(run.damping_c) + ": must be >= 0 (1/s)");
        s.damping_c = run.damping_c;
    }
    if (run.frames < 0)
        refuse("--frames " + std::to_string(run.frames) + ": must be >= 0");
    const std::int64_t steps = steps_estimate(config);
    OutputConfig& o = config.output;
    o.frame_interval = run.frames == 0 ? 0 : std::max<std::int64_t>(1, steps / run.frames);
    o.history_interval = std::max<std::int64_t>(1, steps / 2000);
    o.progress_interval = std::max<std::int64_t>(1, steps / 1000);
}

GridAxis centred_axis(double lo, double hi, double step, std::int64_t min_sites) {
    GridAxis a;
    a.step = step;
    a.n = std::max<std::int64_t>(min_sites, std::llround((hi - lo) / step));
    a.n = std::max<std::int64_t>(a.n, 1);
    a.first = 0.5 * (lo + hi) - 0.5 * static_cast<double>(a.n - 1) * step;
    return a;
}

std::array<GridAxis, 3> block_grid(const std::array<double, 3>& size, double d) {
    std::array<GridAxis, 3> g;
    for (std::size_t k = 0; k < 3; ++k) {
        if (!(std::isfinite(size[k]) && size[k] > 0)) {
            refuse(std::string("--size ") + "xyz"[k] + " = " + num(size[k]) +
                   ": must be a length > 0 (m)");
        }
        g[k] = centred_axis(0, size[k], d, 2);
    }
    return g;
}

std::array<double, 2> band(const GridAxis& axis, double center, double width) {
    const std::int64_t n = std::clamp<std::int64_t>(std::llround(width / axis.step), 1, axis.n);
    // First site index of the n sites centred nearest `center`.
    const double start = (center - axis.first) / axis.step - 0.5 * static_cast<double>(n - 1);
    const std::int64_t i0 = std::clamp<std::int64_t>(std::llround(start), 0, axis.n - n);
    return {axis.first + (static_cast<double>(i0) - 0.5) * axis.step,
            axis.first + (static_cast<double>(i0 + n) - 0.5) * axis.step};
}

Region box_region(const Vec3& min, const Vec3& max) {
    Region r;
    r.shape = RegionShape::Box;
    r.min = min;
    r.max = max;
    return r;
}

Region face_region(int axis, int side, std::optional<double> depth) {
    Region r;
    r.shape = RegionShape::Face;
    r.axis = axis;
    r.side = side;
    r.depth = depth;
    return r;
}

Region cylinder_region(int axis, const Vec3& center, double radius) {
    Region r;
    r.shape = RegionShape::Cylinder;
    r.axis = axis;
    r.center = center;
    r.radius = radius;
    return r;
}

BoundaryConfig fixed_boundary(const std::string& name, const Region& region,
                              std::array<bool, 3> components) {
    BoundaryConfig b;
    b.name = name;
    b.type = BoundaryType::Fixed;
    b.region = region;
    b.components = components;
    return b;
}

BoundaryConfig velocity_boundary(const std::string& name, const Region& region,
                                 const Vec3& velocity, std::array<bool, 3> components) {
    BoundaryConfig b;
    b.name = name;
    b.type = BoundaryType::Velocity;
    b.region = region;
    b.velocity = velocity;
    b.components = components;
    return b;
}

void finish_model(BuiltModel& model) {
    model.config = parse_model_config(to_json(model.config));
    validate_model(model.config, model.data);
}

} // namespace dlsm::builders
