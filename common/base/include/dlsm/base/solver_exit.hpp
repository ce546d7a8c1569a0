#pragma once
// Exit statuses of dlsm-solve, the contract between the solver and whoever launches it (the
// daemon's launcher, scripts). Documented in docs/FORMATS.md ("The results folder").

namespace dlsm {

inline constexpr int kSolveCompleted = 0;   // the run reached its last step; results complete
inline constexpr int kSolveFailed = 1;      // an internal or I/O failure (run.json: failed)
inline constexpr int kSolveBadInput = 2;    // the model or the options were refused; nothing ran
inline constexpr int kSolveInterrupted = 3; // SIGTERM/SIGINT: a checkpoint was written, restartable
// The run diverged: a history row held a non-finite value or an energy above the runaway
// bound (physics::Simulation::divergence). run.json: failed, its message names the step and
// the reason; the frames and history.csv hold the run up to that step. Not restartable (the
// state is garbage); the same on every rank count.
inline constexpr int kSolveDiverged = 4;

} // namespace dlsm
