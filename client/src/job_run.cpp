// `dlsm run MODEL_DIR --ranks N [--threads T] [-o DIR]`: the same job as `dlsm submit`, on this
// machine and without a daemon: validates the model, runs exactly the command the daemon's
// launcher runs (protocol::solver_argv: mpirun … dlsm-solve …) with a progress display fed by
// the solver's progress lines, then merges the results (merge_results).
#include <signal.h>
#include <unistd.h>

#include <cstring>
#include <iostream>

#include <CLI/CLI.hpp>
#include <fmt/format.h>

#include "cli_support.hpp"
#include "commands.hpp"
#include "dlsm/base/solver_exit.hpp"
#include "dlsm/collector/collector.hpp"
#include "dlsm/model/model_data.hpp"
#include "dlsm/protocol/protocol_job.hpp"
#include "dlsm/results/result_files.hpp"
#include "job_connection.hpp"
#include "job_process.hpp"
#include "job_progress.hpp"
#include "job_scheduler.hpp"

namespace dlsm::client {

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

struct RunArgs {
    fs::path model;
    fs::path out;
    int ranks = 1;
    int threads = 1;
    std::string decomp;
    bool force = false;
    bool no_merge = false;
    bool json = false;
    std::string solver, mpirun;
};

void run_local(RunArgs a) {
    try {
        load_model(a.model);
    } catch (const Error& e) {
        const std::string what = e.what();
        throw Error(e.code(),
                    what.starts_with(a.model.string()) ? what : a.model.string() + ": " + what);
    }
    if (a.out.empty())
        a.out = a.model.string() + "-results";
    protocol::JobSpec spec;
    spec.ranks = a.ranks;
    spec.threads = a.threads;
    if (!a.decomp.empty()) {
        std::array<int, 3> d{};
        if (std::sscanf(a.decomp.c_str(), "%dx%dx%d", &d[0], &d[1], &d[2]) != 3 ||
            d[0] * d[1] * d[2] != a.ranks) {
            throw UsageError("--decomp \"" + a.decomp +
                             "\" is not a process grid AxBxC with A·B·C = --ranks");
        }
        spec.decomposition = d;
    }
    protocol::SolverCommand cmd;
    const auto mpirun = find_in_path(a.mpirun.empty() ? "mpirun" : a.mpirun);
    if (!mpirun)
        throw Error(ErrorCode::Io,
                    "cannot find mpirun in PATH (Debian: apt-get install openmpi-bin)");
    cmd.mpirun = mpirun->string();
    cmd.solver = a.solver.empty() ? find_solver_program().string() : a.solver;
    auto argv = protocol::solver_argv(cmd, spec, a.model, a.out, false, false);
    if (a.force)
        argv.push_back("--force");
    ::setenv("OMP_NUM_THREADS", std::to_string(a.threads).c_str(), 1);

    const bool tty = !a.json && isatty(STDOUT_FILENO);
    ProgressView view(stdout, tty);
    PipedChild child(argv);
    while (auto line = child.next_line()) {
        if (line->stderr_line) { // the solver's and mpirun's messages, on stderr
            view.message(line->text, stderr);
            continue;
        }
        const std::string& text = line->text;
        const auto j = text.empty() || text[0] != '{' ? json() : json::parse(text, nullptr, false);
        if (j.is_object() && j.contains("step")) {
            if (a.json) {
                std::cout << j.dump() << std::endl;
            } else {
                view.progress(j);
            }
        } else if (!a.json) {
            view.message(text);
        }
    }
    const int status = child.wait();
    view.finish();
    if (status != kSolveCompleted) {
        // A solver that died (a rank killed, out of memory) left run.json "running".
        try {
            // (mpirun's 128 + N: a rank ended by signal N)
            const std::string how = status > 128 && status < 128 + NSIG
                                        ? fmt::format("status {} (a rank ended by signal {}, {})",
                                                      status, status - 128, strsignal(status - 128))
                                        : fmt::format("status {}", status);
            (void)record_run_end(
                a.out, RunStatus::Failed,
                fmt::format("{} exited with {} without the run's end recorded", argv[0], how));
        } catch (const Error& e) {
            std::cerr << "dlsm: warning: " << e.what() << "\n";
        }
        std::string why;
        if (status == kSolveDiverged) {
            // (run.json, written just before that exit, says at which step and why)
            try {
                const RunManifest m = read_run_manifest(a.out);
                if (m.message)
                    why = ": " + *m.message;
            } catch (const Error&) {
            }
        }
        throw Error(status == kSolveBadInput ? ErrorCode::InvalidModel : ErrorCode::Io,
                    fmt::format("the run failed: {} exited with status {} (results in {}){}",
                                argv[0], status, a.out.string(), why));
    }
    json done{{"event", "done"}, {"state", "completed"}, {"results", a.out.string()}};
    if (!a.no_merge) {
        const MergeReport r = merge_results(a.out, MergeOptions{});
        done["merged"] = r.h5_path.string();
        if (!a.json) {
            std::cout << "merged " << r.merged_frames.size()
                      << " frame(s): " << r.xdmf_path.string() << "  (open in ParaView)\n";
        }
    }
    if (a.json)
        std::cout << done.dump() << std::endl;
}

} // namespace

void add_run_command(CLI::App& app) {
    auto a = std::make_shared<RunArgs>();
    auto* cmd = app.add_subcommand(
        "run", "run a model on this machine (mpirun, no daemon), then merge the results");
    cmd->add_option("MODEL_DIR", a->model, "model folder")
        ->required()
        ->check(CLI::ExistingDirectory);
    cmd->add_option("--ranks", a->ranks, "MPI ranks")
        ->required()
        ->check(CLI::Range(1, protocol::kMaxRanks));
    cmd->add_option("--threads", a->threads, "OpenMP threads per rank")
        ->check(CLI::Range(1, protocol::kMaxThreads));
    cmd->add_option("--decomp", a->decomp, "process grid AxBxC");
    cmd->add_option("-o,--output", a->out, "results folder (default MODEL_DIR-results)");
    cmd->add_flag("--force", a->force, "replace a previous run in the results folder");
    cmd->add_flag("--no-merge", a->no_merge, "do not merge the per-rank files at the end");
    cmd->add_flag("--json", a->json, "print progress records and a final summary as JSON lines");
    cmd->add_option("--solver", a->solver, "dlsm-solve (default: next to dlsm, ../solver/, PATH)");
    cmd->add_option("--mpirun", a->mpirun, "mpirun (default: PATH)");
    refuse_scheduler_options(*cmd, "run");
    cmd->callback([a] { run_local(*a); });
}

} // namespace dlsm::client
