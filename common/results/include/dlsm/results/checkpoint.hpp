#pragma once
// Restart data written by the solver (docs/FORMATS.md, "Checkpoints"): one HDF5 file per rank
// per checkpoint and an index, checkpoint/latest.json, that is replaced atomically only after
// every rank's file is complete. The index carries each file's size and SHA-256, so a torn or
// truncated checkpoint is detected and never used.

#include <array>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <span>
#include <string>
#include <vector>

#include "dlsm/model/model_config.hpp"

namespace dlsm {

inline constexpr int kCheckpointFormatVersion = 1;

// One rank's complete dynamic state after `step` steps (u at t_step, v at t_step − Δt/2).
struct CheckpointData {
    std::int64_t step = 0;
    double dt = 0; // s: must equal the restarted run's
    int rank = 0;
    int nranks = 1;
    std::array<int, 3> decomposition{1, 1, 1};
    std::string model_fingerprint;  // SHA-256 of model.json and particles.h5
    std::int64_t broken_copies = 0; // broken bond copies owned by this rank

    // Owned particles, in the rank's local order (global id ascending).
    std::vector<std::int64_t> id;
    std::vector<Vec3> u; // m
    std::vector<Vec3> v; // m/s

    // Bond copies of the owned particles, in the rank's CSR order.
    std::vector<std::int64_t> bond_partner; // global id of the other end (for verification)
    std::vector<std::int32_t> bond_state;   // 0 intact, 2 broken
    std::vector<double> damage_n, damage_s;
    std::vector<Vec3> bond_slip; // empty without friction

    // Contacts of never-bonded particles: per owned particle [offset[i], offset[i+1]).
    std::int64_t contacts_built_step = -1;
    std::vector<std::int64_t> contact_offset;  // n + 1 entries, or empty
    std::vector<std::int64_t> contact_partner; // global ids
    std::vector<std::array<std::int32_t, 3>> contact_image;
    std::vector<Vec3> contact_slip;
    std::vector<Vec3> contact_u_at_build; // n entries, or empty
};

// "checkpoint/ckpt_000000012000.rank_0003.h5" under the results folder.
std::filesystem::path checkpoint_file_name(std::int64_t step, int rank);

// The four per-bond-copy columns (bond_partner, bond_state, damage_n, damage_s) can be written
// from sources and read into sinks chunk by chunk (at most chunk_rows rows per call) instead of
// through CheckpointData (left empty), so a checkpoint of a large rank never holds them whole.
// Sources: fill(first row, out); all four or none. Sinks: sink(c, first row, chunk), c the data
// read so far (id, u and v complete).
struct CheckpointBondSources {
    std::size_t rows = 0; // bond copies
    std::function<void(std::size_t first, std::span<std::int64_t> out)> partner;
    std::function<void(std::size_t first, std::span<std::int32_t> out)> state;
    std::function<void(std::size_t first, std::span<double> out)> damage_n, damage_s;
    std::size_t chunk_rows = std::size_t(1) << 20; // ≥ 1
};
struct CheckpointBondSinks {
    template <class T>
    using Sink =
        std::function<void(const CheckpointData& c, std::size_t first, std::span<const T> chunk)>;
    Sink<std::int64_t> partner;
    Sink<std::int32_t> state;
    Sink<double> damage_n, damage_s;
    std::size_t chunk_rows = std::size_t(1) << 20; // ≥ 1
};

// What write_checkpoint_h5 writes, as views of the caller's arrays (the solver's own: a
// checkpoint copies none of its per-particle state), fields as in CheckpointData.
struct CheckpointView {
    std::int64_t step = 0;
    double dt = 0;
    int rank = 0;
    int nranks = 1;
    std::array<int, 3> decomposition{1, 1, 1};
    std::string model_fingerprint;
    std::int64_t broken_copies = 0;
    std::span<const std::int64_t> id;
    std::span<const Vec3> u, v;
    std::span<const std::int64_t> bond_partner;
    std::span<const std::int32_t> bond_state;
    std::span<const double> damage_n, damage_s;
    std::span<const Vec3> bond_slip;
    std::int64_t contacts_built_step = -1;
    std::span<const std::int64_t> contact_offset;
    std::span<const std::int64_t> contact_partner;
    std::span<const std::array<std::int32_t, 3>> contact_image;
    std::span<const Vec3> contact_slip;
    std::span<const Vec3> contact_u_at_build;
};
CheckpointView view_of(const CheckpointData& data);

void write_checkpoint_h5(const std::filesystem::path& path, const CheckpointView& data,
                         const CheckpointBondSources* bonds = nullptr);
void write_checkpoint_h5(const std::filesystem::path& path, const CheckpointData& data,
                         const CheckpointBondSources* bonds = nullptr);
// Error(InvalidResult)
CheckpointData read_checkpoint_h5(const std::filesystem::path& path,
                                  const CheckpointBondSinks& sinks = {});

struct CheckpointFile {
    std::string name;      // relative to the results folder
    std::int64_t size = 0; // bytes
    std::string sha256;
};

// checkpoint/latest.json: the last complete checkpoint.
struct CheckpointIndex {
    std::int64_t step = 0;
    int nranks = 1;
    std::array<int, 3> decomposition{1, 1, 1};
    double dt = 0;
    std::string model_fingerprint;
    std::vector<CheckpointFile> files; // one per rank, rank order
};

inline constexpr const char* kCheckpointIndex = "checkpoint/latest.json";

void write_checkpoint_index(const std::filesystem::path& results_dir, const CheckpointIndex& index);
// Reads the index and verifies every file's size and SHA-256: Error(InvalidResult) naming the
// file for a missing, truncated or altered one. Error(Io) if there is no index.
CheckpointIndex read_checkpoint_index(const std::filesystem::path& results_dir);

} // namespace dlsm
