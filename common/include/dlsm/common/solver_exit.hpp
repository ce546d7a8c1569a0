#pragma once
// Exit statuses of dlsm-solve, the contract between the solver and whoever launches it (the
// daemon's launcher, scripts). Documented in docs/FORMATS.md ("The results folder").

namespace dlsm {

inline constexpr int kSolveCompleted = 0;   // the run reached its last step; results complete
inline constexpr int kSolveFailed = 1;      // an internal or I/O failure (run.json: failed)
inline constexpr int kSolveBadInput = 2;    // the model or the options were refused; nothing ran
inline constexpr int kSolveInterrupted = 3; // SIGTERM/SIGINT: a checkpoint was written, restartable

} // namespace dlsm
