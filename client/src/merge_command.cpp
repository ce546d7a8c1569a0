// `dlsm merge RESULTS_DIR [-o OUT_DIR] [--no-plots] [--json]`: the Collector on a results
// folder (common/collector.hpp), with a progress bar on a terminal.
#include <unistd.h>

#include <cstdio>
#include <iostream>

#include <nlohmann/json.hpp>

#include "cli_support.hpp"
#include "commands.hpp"
#include "dlsm/collector/collector.hpp"

namespace dlsm::client {

namespace {

struct MergeArgs {
    std::filesystem::path results;
    std::filesystem::path out;
    bool no_plots = false;
    bool json = false;
};

// "frame 4", "frames 4-60 (57)", "frames 2, 5-9 (6)".
std::string frame_list(const std::vector<int>& frames) {
    std::string out = frames.size() == 1 ? "frame " : "frames ";
    for (std::size_t k = 0; k < frames.size();) {
        std::size_t end = k;
        while (end + 1 < frames.size() && frames[end + 1] == frames[end] + 1)
            ++end;
        out += (k ? ", " : "") + std::to_string(frames[k]);
        if (end > k)
            out += "-" + std::to_string(frames[end]);
        k = end + 1;
    }
    if (frames.size() > 1)
        out += " (" + std::to_string(frames.size()) + ")";
    return out;
}

void run_merge(const MergeArgs& a) {
    MergeOptions opt;
    opt.out_dir = a.out;
    opt.plots = !a.no_plots;
    const bool tty = !a.json && isatty(STDERR_FILENO);
    if (tty) {
        opt.progress = [](std::size_t done, std::size_t total) {
            const int width = 30;
            const int filled = total ? int(width * done / total) : width;
            std::fprintf(stderr, "\rmerging [%-*s] %zu/%zu frames", width,
                         std::string(std::size_t(filled), '#').c_str(), done, total);
            if (done == total)
                std::fprintf(stderr, "\n");
        };
    }
    if (!std::filesystem::exists(a.results / "run.json")) {
        if (std::filesystem::exists(a.results / "model.json")) {
            throw UsageError(a.results.string() +
                             " is a model folder (model.json), not a results folder: run it "
                             "first (dlsm run " +
                             a.results.string() +
                             " -o RESULTS, or dlsm submit), then merge "
                             "RESULTS");
        }
        throw UsageError(a.results.string() +
                         ": not a results folder (no run.json: dlsm-solve writes it when a run "
                         "starts)");
    }
    const MergeReport r = merge_results(a.results, opt);
    if (a.json) {
        nlohmann::json j{{"run_status", to_string(r.run_status)},
                         {"particles", r.particles},
                         {"merged_frames", r.merged_frames},
                         {"h5", r.h5_path.string()},
                         {"xdmf", r.xdmf_path.string()},
                         {"history", r.history_path.string()},
                         {"plots_made", r.plots_made},
                         {"plots_message", r.plots_message}};
        j["run_message"] = r.run_message;
        j["missing_frames"] = nlohmann::json::array();
        for (const auto& m : r.missing_frames) {
            j["missing_frames"].push_back({{"frame", m.frame},
                                           {"step", m.step},
                                           {"missing_ranks", m.missing_ranks},
                                           {"partial", m.partial()}});
        }
        std::cout << j.dump(2) << std::endl;
        return;
    }
    std::cout << "merged " << r.merged_frames.size() << " frame(s) of " << r.particles
              << " particles (run " << to_string(r.run_status) << ")\n";
    if (!r.run_message.empty() && r.run_status != RunStatus::Completed)
        std::cout << "  the run " << to_string(r.run_status) << ": " << r.run_message << "\n";
    std::vector<int> unwritten;
    for (const auto& m : r.missing_frames) {
        if (m.partial()) {
            std::cout << "not merged: frame " << m.frame << " (step " << m.step << ") is partly "
                      << "written: " << m.missing_ranks.size() << " of " << m.nranks
                      << " rank files missing\n";
        } else {
            unwritten.push_back(m.frame);
        }
    }
    if (!unwritten.empty()) {
        std::cout << "not merged: " << frame_list(unwritten)
                  << (r.run_status == RunStatus::Running ? " not written yet (the run is running)"
                                                         : " never written (the run ended before)")
                  << "\n";
    }
    std::cout << "  " << r.h5_path.string() << "\n  " << r.xdmf_path.string()
              << "  (open in ParaView)\n";
    if (!r.history_path.empty())
        std::cout << "  " << r.history_path.string() << "\n";
    for (const auto& p : r.plot_images)
        std::cout << "  " << p.string() << "\n";
    if (!r.plots_message.empty())
        std::cout << "plots: " << r.plots_message << "\n";
}

} // namespace

void add_merge_command(CLI::App& app) {
    auto args = std::make_shared<MergeArgs>();
    auto* cmd = app.add_subcommand(
        "merge",
        "merge a results folder's per-rank files into one HDF5 + XDMF file, CSV and plots");
    cmd->add_option("results", args->results, "results folder (run.json, frames/)")
        ->required()
        ->check(CLI::ExistingDirectory);
    cmd->add_option("-o,--output", args->out, "output folder (default RESULTS/merged)");
    cmd->add_flag("--no-plots", args->no_plots, "write the gnuplot scripts but do not run gnuplot");
    cmd->add_flag("--json", args->json, "print the merge report as JSON");
    cmd->callback([args] { run_merge(*args); });
}

} // namespace dlsm::client
