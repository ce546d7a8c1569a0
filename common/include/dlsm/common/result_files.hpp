#pragma once
// Per-rank result files written by the solver while it runs, and their names.
// Format and version: docs/FORMATS.md. Every file is written to "<name>.tmp" and renamed when
// closed, so a file with its final name is complete (what the daemon may ship).

#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "dlsm/common/model_config.hpp"

namespace dlsm {

inline constexpr int kFrameFormatVersion = 1;

// One output frame of the particles owned by one rank, ordered by global id ascending.
struct FrameData {
    std::int64_t step = 0;
    double time = 0; // s
    int frame = 0;   // frame index, 0-based, increasing with step
    int rank = 0;
    int nranks = 1;
    std::vector<std::int64_t> id;
    std::vector<Vec3> displacement;  // m        (empty when not an output field)
    std::vector<Vec3> velocity;      // m/s      (empty when not an output field)
    std::vector<Sym6> strain;        // 1, Voigt (empty when not an output field)
    std::vector<float> damage;       // 1: broken bonds / initial bonds (empty when not a field)
    std::vector<std::int32_t> broken_bonds; // count, present with damage

    std::size_t size() const { return id.size(); }
};

// "frames/frame_000012.rank_0003.h5" under the results folder.
std::filesystem::path frame_file_name(int frame, int rank);
// Parses a frame file name back to (frame, rank); nullopt for any other name.
std::optional<std::pair<int, int>> parse_frame_file_name(const std::string& file_name);

void write_frame_h5(const std::filesystem::path& path, const FrameData& frame);
FrameData read_frame_h5(const std::filesystem::path& path); // throws Error(InvalidResult)

// Atomically replaces `path` with `contents` (write to "<path>.tmp", fsync, rename).
void write_file_atomic(const std::filesystem::path& path, const std::string& contents);

} // namespace dlsm
