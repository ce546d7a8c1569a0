// dlsm-solve: the DLSM solver executable, run under mpirun (one rank is the serial run).
//   mpirun -np N dlsm-solve MODEL_DIR -o RESULTS_DIR [--decomp 2x2x1] [--threads T]
//   dlsm-solve cut MODEL_DIR --ranks N [--decomp AxBxC] [--force]
#include <csignal>
#include <iostream>
#include <stdexcept>
#include <string>

#include <CLI/CLI.hpp>
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

#include "dlsm/base/error.hpp"
#include "dlsm/base/solver_exit.hpp"
#include "dlsm/driver/solve.hpp"
#include "dlsm/parallel/mpi_comm.hpp"
#include "dlsm/physics/simulation.hpp"

namespace {
extern "C" void on_signal(int) {
    dlsm::driver::request_stop();
}
} // namespace

int main(int argc, char** argv) try {
    dlsm::parallel::MpiSession mpi(argc, argv);
    dlsm::parallel::MpiComm comm;
    // Logs go to stderr; stdout carries only the progress lines (JSON, one per line).
    spdlog::set_default_logger(spdlog::stderr_color_mt("dlsm-solve"));
    spdlog::set_pattern("dlsm-solve: %^%l%$: %v");

    CLI::App app{"dlsm-solve: the distinct lattice spring model solver (MPI + OpenMP)"};
    app.set_version_flag("--version", DLSM_VERSION);
    dlsm::driver::SolveOptions opt;
    std::string decomp;
    app.add_option("model", opt.model_dir, "model folder (model.json + particles.h5)")
        ->check(CLI::ExistingDirectory);
    app.add_option("-o,--output", opt.results_dir, "results folder (created)");
    app.add_option("--decomp", decomp, "process grid AxBxC (default: the least ghost volume)");
    app.add_option("--threads", opt.threads, "OpenMP threads per rank")->check(CLI::Range(1, 1024));
    app.add_flag("--restart", opt.restart, "continue from the results folder's last checkpoint");
    app.add_flag("--force", opt.force, "replace a previous run in the results folder");
    app.add_flag("-q,--quiet", opt.quiet, "no progress lines on stdout");

    auto* cut = app.add_subcommand("cut", "the domain cutter: write the per-rank partition files");
    std::filesystem::path cut_model;
    int cut_ranks = 1;
    std::string cut_decomp;
    bool cut_force = false;
    cut->add_option("model", cut_model, "model folder")->required()->check(CLI::ExistingDirectory);
    cut->add_option("--ranks", cut_ranks, "number of ranks")
        ->required()
        ->check(CLI::Range(1, 1 << 20));
    cut->add_option("--decomp", cut_decomp, "process grid AxBxC");
    cut->add_flag("--force", cut_force, "replace an existing partition");

    try {
        app.parse(argc, argv);
    } catch (const CLI::ParseError& e) {
        if (e.get_exit_code() == static_cast<int>(CLI::ExitCodes::Success))
            return comm.rank() == 0 ? app.exit(e) : 0; // --help
        if (comm.rank() == 0) {
            std::cerr << "dlsm-solve: error: " << e.what() << "\n"
                      << "Run with --help for more information.\n";
        }
        return dlsm::kSolveBadInput;
    }
    try {
        std::optional<std::array<int, 3>> grid;
        if (*cut) {
            if (!cut_decomp.empty())
                grid = dlsm::driver::parse_decomposition(cut_decomp);
            return dlsm::driver::cut(cut_model, cut_ranks, grid, cut_force, comm);
        }
        if (opt.model_dir.empty() || opt.results_dir.empty()) {
            if (comm.rank() == 0) {
                std::cerr << "dlsm-solve: error: give MODEL_DIR and -o RESULTS_DIR (see --help)\n";
            }
            return dlsm::kSolveBadInput;
        }
        if (!decomp.empty())
            opt.decomposition = dlsm::driver::parse_decomposition(decomp);
        try {
            dlsm::physics::structured_simd(); // DLSM_SIMD, if set, must name a set this CPU runs
        } catch (const std::invalid_argument& e) {
            throw dlsm::Error(dlsm::ErrorCode::InvalidConfig,
                              std::string("environment DLSM_SIMD: ") + e.what());
        }
    } catch (const dlsm::Error& e) {
        if (comm.rank() == 0)
            std::cerr << "dlsm-solve: error: " << e.what() << "\n";
        return dlsm::kSolveBadInput;
    }
    // SIGTERM/SIGINT sent to the ranks, or SIGUSR1 sent to mpirun (which forwards SIGUSR1 to
    // every rank but kills them on SIGTERM): checkpoint, then exit with kSolveInterrupted.
    std::signal(SIGTERM, on_signal);
    std::signal(SIGINT, on_signal);
    std::signal(SIGUSR1, on_signal);
    // mpirun closes the ranks' stdout while it forwards a signal: a progress line written then
    // must not kill the rank before it has written its checkpoint.
    std::signal(SIGPIPE, SIG_IGN);
    // solve() reports its own errors collectively and returns a kSolve* status; what still
    // escapes it (a bug: an error thrown outside its handlers) must not abort the rank (exit
    // 134, no message): its status and message, on this rank's stderr.
    try {
        return dlsm::driver::solve(opt, comm);
    } catch (const dlsm::Error& e) {
        std::cerr << "dlsm-solve: error: " << e.what() << std::endl;
        return dlsm::driver::exit_status(e);
    } catch (const std::exception& e) {
        std::cerr << "dlsm-solve: error: " << e.what() << std::endl;
        return dlsm::kSolveFailed;
    }
} catch (const std::exception& e) { // an error outside every handler: a message, not abort()
    std::cerr << "dlsm-solve: error: " << e.what() << std::endl;
    return dlsm::kSolveFailed;
} catch (...) {
    std::cerr << "dlsm-solve: error: unknown exception" << std::endl;
    return dlsm::kSolveFailed;
}
