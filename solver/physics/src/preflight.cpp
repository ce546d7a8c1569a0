#include "dlsm/physics/preflight.hpp"

#include <sstream>

#include "dlsm/base/error.hpp"
#include "dlsm/physics/comm.hpp"
#include "dlsm/physics/local_model.hpp"

namespace dlsm::physics {

std::int64_t run_steps(const ModelConfig& config, const TimeStepInfo& time_step) {
    try {
        return total_steps(config.solver, time_step.dt);
    } catch (const ConfigError& e) {
        std::ostringstream msg;
        msg.precision(6);
        msg << e.what() << " (dt_crit = " << time_step.critical << " s from " << time_step.source
            << "; it scales with sqrt(particle mass / bond stiffness): check /particles/volume "
               "and the materials' density and youngs_modulus)";
        throw ConfigError(e.path(), msg.str().substr(e.path().size() + 2));
    }
}

PreflightReport preflight(const ModelConfig& config, const ModelData& data) {
    SelfComm comm;
    SetupOptions options;
    options.keep_reference_positions = false;
    Simulation sim(config, make_serial_model(config, data), comm, options);
    PreflightReport r;
    r.time_step = sim.time_step();
    r.steps = run_steps(config, r.time_step);
    return r;
}

} // namespace dlsm::physics
