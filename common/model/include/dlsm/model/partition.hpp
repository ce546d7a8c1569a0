#pragma once
// Per-rank partition files written by the domain cutter (`dlsm-solve cut`, or implicitly by the
// solver): MODEL_DIR/partition/<npx>x<npy>x<npz>/rank_RRRR.h5 and partition.json. Each file
// holds one rank's owned particles with their bonds (from the owned end, partner ids ascending)
// and the ghost ids the rank needs with their owners. Format: docs/FORMATS.md, "Partitions".

#include <array>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <span>
#include <string>
#include <vector>

#include "dlsm/model/model_data.hpp"

namespace dlsm {

inline constexpr int kPartitionFormatVersion = 1;

struct PartitionData {
    int rank = 0;
    int nranks = 1;
    std::array<int, 3> decomposition{1, 1, 1};
    std::array<int, 3> coords{0, 0, 0};
    std::string model_fingerprint;
    Vec3 subdomain_lo{}, subdomain_hi{}; // m (±inf at open ends)
    Bounds global_bounds;
    std::int64_t global_particles = 0, global_bonds = 0;
    double measured_alpha = 0; // 1/m (random packings), 0 otherwise

    std::vector<std::int64_t> id; // owned, ascending
    std::vector<Vec3> position;   // m
    std::vector<double> volume;   // m^3
    std::vector<double> radius;   // m
    std::vector<std::int32_t> material;
    std::vector<std::int64_t> bond_offset;  // n + 1
    std::vector<std::int64_t> bond_partner; // global ids
    std::vector<Vec3> bond_vector;          // m: owner → partner, canonical (see the solver)
    std::vector<std::int32_t> bond_material;
    std::vector<std::array<std::int64_t, 2>> ghost_needs; // (global id, owner rank)
};

// "partition/2x2x1" under the model folder.
std::filesystem::path partition_dir_name(const std::array<int, 3>& decomposition);
std::filesystem::path partition_file_name(int rank); // "rank_0003.h5"

// A bond column with a source is written chunk by chunk from it — source(first row, out) fills
// rows [first, first + out.size()) — instead of from PartitionData (left empty), so a cutter
// never holds the column whole (the 24-byte vectors of every copy, the 8-byte partner ids). With
// a partner source the rows are bond_offset.back().
struct BondSources {
    std::function<void(std::size_t first, std::span<std::int64_t> out)> partner;
    std::function<void(std::size_t first, std::span<Vec3> out)> vector;
    std::function<void(std::size_t first, std::span<std::int32_t> out)> material;
    std::size_t chunk_rows = std::size_t(1) << 20; // ≥ 1
};
void write_partition_h5(const std::filesystem::path& path, const PartitionData& data,
                        const BondSources& sources = {});
// Error(InvalidModel). A bond column with a sink is handed to it in order, in chunks of at most
// chunk_rows rows — sink(p, first row, chunk), p the data read so far (its particle columns and
// bond_offset complete: p.bond_offset.back() rows in all) — instead of being kept in
// PartitionData (left empty): a reader that condenses the columns never holds the whole of any
// of them (the solver's set-up memory peak).
struct BondSinks {
    template <class T>
    using Sink =
        std::function<void(const PartitionData& p, std::size_t first, std::span<const T> chunk)>;
    Sink<std::int64_t> partner;
    Sink<Vec3> vector;
    Sink<std::int32_t> material;
    std::size_t chunk_rows = std::size_t(1) << 20; // ≥ 1
};
PartitionData read_partition_h5(const std::filesystem::path& path, const BondSinks& sinks = {});

// partition.json of a partition folder: what it was cut from.
struct PartitionIndex {
    int nranks = 1;
    std::array<int, 3> decomposition{1, 1, 1};
    std::string model_fingerprint;
};
void write_partition_index(const std::filesystem::path& dir, const PartitionIndex& index);
// std::nullopt-like: throws Error(Io) when the folder has no partition.json.
PartitionIndex read_partition_index(const std::filesystem::path& dir);

// SHA-256 over model.json and particles.h5 of a model folder: what a partition or checkpoint
// was made from.
std::string model_fingerprint(const std::filesystem::path& model_dir);

} // namespace dlsm
