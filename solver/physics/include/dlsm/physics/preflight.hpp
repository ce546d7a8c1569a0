#pragma once
// The checks the solver's set-up runs on a model, without MPI and without files: `dlsm validate`
// and the daemon's validator on submit run them, so that a model they call valid is one
// dlsm-solve accepts (docs/FORMATS.md, "Validation").

#include <cstdint>

#include "dlsm/model/model_config.hpp"
#include "dlsm/model/model_data.hpp"
#include "dlsm/physics/simulation.hpp"

namespace dlsm::physics {

struct PreflightReport {
    TimeStepInfo time_step; // the Δt the run takes and its stable limit Δt_crit
    std::int64_t steps = 0; // the run's number of steps at that Δt
};

// The number of steps of a run at time_step.dt: total_steps(), with a duration that takes 2^63
// steps or more refused as Error(InvalidConfig) naming solver.duration, Δt and Δt_crit and what
// sets Δt_crit (the particles' masses: density × /particles/volume, and the bond stiffness).
// The driver calls it after the set-up; preflight() too.
std::int64_t run_steps(const ModelConfig& config, const TimeStepInfo& time_step);

// Runs the solver's set-up on the whole model as one rank (SelfComm): the micro parameters and
// their damage laws, the boundary conditions and initial conditions resolved to particles, the
// stable time step (the same power iteration and SC-18 bound as the parallel run: their sums
// are exact, so Δt_crit has the same bits on any rank count) with solver.dt refused above it,
// and run_steps(). Throws the solver's Error (InvalidConfig, InvalidModel, Unstable) with its
// message. Cost: one serial set-up (memory of the order of the solver's on one rank holding
// the model, and 50 force evaluations); `config` and `data` as load_model() returns them
// (validated).
PreflightReport preflight(const ModelConfig& config, const ModelData& data);

} // namespace dlsm::physics
