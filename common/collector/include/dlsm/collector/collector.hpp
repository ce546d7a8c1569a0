#pragma once
// The Collector: merges the per-rank files of a results folder (docs/FORMATS.md, "The results
// folder") into one HDF5 file ordered by global particle id, an XDMF sidecar for ParaView, a copy
// of the time histories and gnuplot scripts (docs/FORMATS.md, "Merged results").
//
// Contracts:
// - Runs on a workstation or the cluster: no MPI, no collectives, single-threaded. Memory is a
//   few arrays of N (the particle count) plus one frame of all ranks at a time, never all
//   frames at once.
// - Reads only files under their final names (the atomic rename contract); `*.tmp` files are
//   ignored. A frame whose file is missing for some rank is skipped and reported, so a run that
//   is still going can be merged: the frames complete so far are merged.
// - All outputs are written under temporary names and renamed into place at the end. A merge
//   that throws leaves every file already in `out_dir` as it was (no file overwritten or
//   deleted) and removes its temporary files.
// - gnuplot is run by fork/exec with an argument vector, never through a shell.

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include "dlsm/results/result_files.hpp"

namespace dlsm {

inline constexpr int kMergedFormatVersion = 1;

struct MergeOptions {
    // Output folder; empty: `results_dir`/merged. Created when missing.
    std::filesystem::path out_dir;
    // Called with (0, total) before the first frame and (k, total) after the k-th merged frame,
    // total = the number of complete frames. May be empty.
    std::function<void(std::size_t done, std::size_t total)> progress;
    // Run gnuplot on the plot scripts (the scripts are written whatever this says).
    bool plots = true;
    // gnuplot program: a name looked up in PATH, or a path (when it contains a '/').
    std::string gnuplot = "gnuplot";
};

// A frame listed in run.json whose file is missing for some ranks (not written yet, still
// being written, or lost): it is not merged.
struct MissingFrame {
    int frame = 0;
    std::int64_t step = 0;
    double time = 0;                    // s
    std::vector<int> missing_ranks;     // ascending
    std::vector<int> in_progress_ranks; // those of missing_ranks with a "<name>.tmp" present
    // Some rank's file (or temp file) exists: the frame was begun. Otherwise no rank wrote any
    // of it: not reached yet (a running run) or never (a run that ended before it).
    bool partial() const { return !in_progress_ranks.empty() || missing_ranks.size() < nranks; }
    std::size_t nranks = 0; // ranks of the run
};

struct MergeReport {
    RunStatus run_status = RunStatus::Running; // run.json's status at the time of the merge
    std::string run_message;                   // run.json's message (why it failed), or ""
    std::int64_t particles = 0;                // N: rows of every merged dataset
    std::vector<int> merged_frames;            // frame indices merged, ascending
    std::vector<MissingFrame> missing_frames;  // frames of run.json not merged, ascending

    std::filesystem::path out_dir;
    std::filesystem::path h5_path;      // out_dir/results.h5
    std::filesystem::path xdmf_path;    // out_dir/results.xdmf
    std::filesystem::path history_path; // out_dir/history.csv; empty: no history.csv yet
    std::vector<std::filesystem::path> plot_scripts; // out_dir/plots/<plot>.gp (always written)
    std::vector<std::filesystem::path> plot_images;  // out_dir/plots/<plot>.png made this time

    bool plots_made = false;   // true iff every script produced its PNG
    std::string plots_message; // why PNGs were not made, or which scripts failed ("" if ok)
};

// Merges `results_dir` (see the contracts above). Throws Error(InvalidResult, "<file>: <what>")
// for a corrupt, foreign or inconsistent input file (run.json, a geometry or frame file: not
// HDF5, wrong format attribute, ids not those of the rank's geometry, step/time/nranks not
// those of run.json or of the other ranks), Error(Io) when a file cannot be read or written.
MergeReport merge_results(const std::filesystem::path& results_dir,
                          const MergeOptions& options = {});

// Strain component orders: frame files store Voigt (xx, yy, zz, yz, xz, xy); the merged file
// stores XDMF Tensor6 (xx, xy, xz, yy, yz, zz). kTensor6FromVoigt[k] is the Voigt index of
// Tensor6 component k.
inline constexpr int kTensor6FromVoigt[6] = {0, 5, 4, 1, 3, 2};

} // namespace dlsm
