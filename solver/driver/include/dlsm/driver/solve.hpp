#pragma once
// The run driver of dlsm-solve: model and partition loading, the step loop with its outputs
// (frames, histories, progress), checkpoints, restart and signals. No MPI: every collective
// operation goes through physics::Comm, so the same driver runs serially and under mpirun.
//
// The loop, for n = first .. N−1 (collective):
//   1. every 10 steps: stop requested on any rank? → checkpoint at n, exit kSolveInterrupted
//   2. frame due at n → least-squares strain of u^n, each rank writes its frame file
//   3. the DLSM step n → n+1 (physics::Simulation::step), recording a history row when due
//   4. history row → rank 0 appends history.csv; the row shows a diverged run
//      (Simulation::divergence: a non-finite value, or energy above the runaway bound) →
//      run.json "failed" naming the step and why, exit kSolveDiverged (every rank alike);
//      progress due → rank 0 appends progress.jsonl
//   5. checkpoint due at n+1 → every rank writes its file, rank 0 the index
// then the final frame at N, history.csv and progress.jsonl fsynced, and run.json "completed".
// A write of any results file that fails (a full disk: ENOSPC) ends the run on every rank:
// the message names the file and the system's reason (strerror) on stderr and in run.json
// "failed", kSolveFailed; history.csv and progress.jsonl keep whole lines only. A run.json that
// cannot be written either (the disk still full) keeps its last status ("running"): the
// message is on stderr and the status is still kSolveFailed (never a signal).

#include <array>
#include <filesystem>
#include <optional>
#include <string>

#include "dlsm/base/error.hpp"
#include "dlsm/physics/comm.hpp"

namespace dlsm::driver {

struct SolveOptions {
    std::filesystem::path model_dir;
    std::filesystem::path results_dir;
    std::optional<std::array<int, 3>> decomposition; // default: choose_grid
    int threads = 0;      // OpenMP threads per rank (0: OMP_NUM_THREADS or the runtime's)
    bool restart = false; // continue from results_dir's last complete checkpoint
    bool force = false;   // replace a previous run in results_dir
    bool quiet = false;   // no progress lines on stdout
};

// Collective. Runs the model; returns a kSolve* exit status. Errors are reported once (by the
// lowest rank that saw them) on stderr, and recorded in run.json ("failed" with the message)
// once the run has started (run.json written); a model or options refused at set-up exit
// kSolveBadInput with no run.json (nothing ran).
int solve(const SolveOptions& options, physics::Comm& comm);

// The kSolve* status of an error: kSolveBadInput for InvalidConfig, InvalidModel and Unstable
// (the model or options refused), kSolveFailed otherwise.
int exit_status(const Error& error);

// Collective (rank 0 works). The domain cutter: writes MODEL_DIR/partition/<AxBxC>/ for
// `nranks` ranks; refuses to replace an existing partition of another model unless `force`.
int cut(const std::filesystem::path& model_dir, int nranks,
        const std::optional<std::array<int, 3>>& decomposition, bool force, physics::Comm& comm);

// "2x2x1" → {2, 2, 1}; Error(InvalidConfig) naming the text otherwise.
std::array<int, 3> parse_decomposition(const std::string& text);

// Async-signal-safe: asks the running loop to checkpoint and stop.
void request_stop();

} // namespace dlsm::driver
