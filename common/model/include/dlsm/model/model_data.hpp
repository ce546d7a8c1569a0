#pragma once
// The particle and bond data of a model (particles.h5) and the whole model folder.
// Format and version: docs/FORMATS.md. HDF5 stays behind this header.

#include <array>
#include <cstdint>
#include <filesystem>
#include <vector>

#include "dlsm/model/model_config.hpp"

namespace dlsm {

inline constexpr int kParticlesFormatVersion = 1;

// Particles in any order; `id` values are global ids: unique, ≥ 0.
struct ParticleSet {
    std::vector<std::int64_t> id;
    std::vector<Vec3> position;         // m: reference position
    std::vector<double> volume;         // m^3: cell volume (mass = density × volume)
    std::vector<double> radius;         // m: contact radius
    std::vector<std::int32_t> material; // index into ModelConfig::materials

    std::size_t size() const { return id.size(); }
};

// Each bond once. pairs[k] = {a, b} with a < b (global ids). The bond takes the micro
// parameters of material[k] (usually the common material of its particles; builders give
// bonds between two materials their own interface material).
struct BondSet {
    std::vector<std::array<std::int64_t, 2>> pairs;
    std::vector<std::int32_t> material;

    std::size_t size() const { return pairs.size(); }
};

struct ModelData {
    ParticleSet particles;
    BondSet bonds;
};

// Axis-aligned bounds of reference positions (m).
struct Bounds {
    Vec3 min{};
    Vec3 max{};
};
Bounds bounds_of(const ParticleSet& particles);

// Region membership of a reference position. `bounds` is the bounding box of all particles
// (Face regions), `spacing` the lattice spacing (default Face depth, tolerance).
bool region_contains(const Region& region, const Vec3& x, const Bounds& bounds, double spacing);

// What a particles.h5 may declare, checked from the datasets' shapes and stored sizes BEFORE
// anything is allocated for them. The reader holds the declared bytes (52 B per particle,
// 20 B per bond) and validate_model() about as much again, so these bound the memory of a
// validation whatever the file says. A daemon may configure lower limits.
struct ModelLimits {
    // Rows of /particles/id. Default 4e8: 21 GB of model data in the validating process (and
    // far more in the solver); beyond any model one machine validates today.
    std::uint64_t max_particles = 400'000'000;
    // Rows of /bonds/pairs. Default 4e9: 10 per particle at max_particles (SC18 has 9, FCC 6).
    std::uint64_t max_bonds = 4'000'000'000;
    // Declared bytes of the seven datasets at most max_expansion times the bytes they store
    // (H5Dget_storage_size, at most the file size), once above free_bytes. The builders'
    // models compress 8-20x in all, up to 83x for a regular lattice on integer coordinates
    // (positions 22x, bond pairs 88x, constant columns ~1000x); zeros deflate ~1000x and
    // unwritten chunks store nothing. So the memory of reading is at most 256 times the
    // file's size (or free_bytes), whatever it declares.
    double max_expansion = 256;
    std::uint64_t free_bytes = std::uint64_t{64} << 20; // declared bytes always allowed: 64 MiB
};

// particles.h5 reader/writer. The writer writes `<path>.tmp` and renames it on success.
// The reader checks dataset names, ranks, shapes and types, and `limits`, and throws
// Error(InvalidModel) naming the dataset.
ModelData read_particles_h5(const std::filesystem::path& path, const ModelLimits& limits = {});
void write_particles_h5(const std::filesystem::path& path, const ModelData& data);

// Consistency of data with config: ids unique and ≥ 0, positions finite, volumes and radii
// > 0, material indices in range, bond ids exist, no self-bonds, no duplicate bonds, a < b,
// bond materials in range; periodic boxes contain the particles and bonds are shorter than half
// a period; every boundary, initial condition and probe selects at least one particle.
// Throws Error(InvalidModel) naming the dataset, the index and the value.
void validate_model(const ModelConfig& config, const ModelData& data);

// A model folder: model.json + particles.h5.
struct Model {
    std::filesystem::path dir;
    ModelConfig config;
    ModelData data;
};
inline constexpr const char* kModelJson = "model.json";
inline constexpr const char* kParticlesH5 = "particles.h5";

// Loads and validates a model folder (config, data, and their consistency); particles.h5
// within `limits`.
Model load_model(const std::filesystem::path& dir, const ModelLimits& limits = {});
// Writes model.json and particles.h5 into `dir` (created if missing), validating first.
void save_model(const std::filesystem::path& dir, const ModelConfig& config, const ModelData& data);

} // namespace dlsm
