#pragma once
// Synthetic results folders (docs/FORMATS.md, "The results folder") for the Collector's tests and
// for make_sample_results: run.json, one geometry file per rank, frame files and history.csv,
// written with the result_files API as dlsm-solve would.
//
// Particles sit on an nx × ny × nz lattice (spacing 1 mm); their global ids are a fixed
// pseudo-random permutation of 5, 7, 9, ... (not contiguous, not in position order), and a
// rank owns a slab along x, as a domain decomposition would: each rank's ids are interleaved
// with the other ranks'. Every field value is a function of (id, frame) only, so the same
// spec with any number of ranks describes the same model state.

#include <algorithm>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <random>
#include <string>
#include <vector>

#include "dlsm/base/atomic_file.hpp"
#include "dlsm/model/model_config.hpp"
#include "dlsm/results/result_files.hpp"

namespace dlsm::sample {

struct Spec {
    int nranks = 1;
    int nx = 6, ny = 4, nz = 3;
    int frames = 3;         // frames written (all ranks)
    int frames_listed = -1; // frames listed in run.json; -1: `frames`
    std::vector<Field> fields{Field::Displacement, Field::Velocity, Field::Strain, Field::Damage};
    RunStatus status = RunStatus::Completed;
    bool history = true;
    int history_rows = 12;
    // Boundary and probe names of the history columns.
    std::vector<std::string> boundaries{"top"};
    std::vector<std::string> probes{"p1"};

    int particles() const { return nx * ny * nz; }
};

inline std::int64_t step_of(int frame) {
    return 100 * static_cast<std::int64_t>(frame);
}
inline double time_of(int frame) {
    return 0.25 * frame;
} // s, exact in binary

inline Vec3 displacement(std::int64_t id, int frame) {
    const double d = static_cast<double>(id);
    return {1e-6 * d + frame, -2e-6 * d + 0.5 * frame, 3e-6 * d - frame};
}
inline Vec3 velocity(std::int64_t id, int frame) {
    const double d = static_cast<double>(id);
    return {0.1 * d + frame / 3.0, 0.2 * d - frame / 7.0, -0.3 * d};
}
// Voigt order xx yy zz yz xz xy: component c of particle id at a frame is id + c / 10 + frame.
inline Sym6 strain_voigt(std::int64_t id, int frame) {
    Sym6 s{};
    for (std::size_t c = 0; c < 6; ++c)
        s[c] = static_cast<double>(id) + 0.1 * static_cast<double>(c) + 1000.0 * frame;
    return s;
}
inline float damage(std::int64_t id, int frame) {
    return static_cast<float>((id * 7 + frame) % 11) / 10.0f;
}
inline std::int32_t broken_bonds(std::int64_t id, int frame) {
    return static_cast<std::int32_t>((id + frame) % 5);
}

struct Particle {
    std::int64_t id;
    Vec3 position;
    std::int32_t material;
    double volume;
    int rank;
};

inline std::vector<Particle> particles(const Spec& spec) {
    const int n = spec.particles();
    std::vector<std::int64_t> ids(static_cast<std::size_t>(n));
    for (int k = 0; k < n; ++k)
        ids[static_cast<std::size_t>(k)] = 5 + 2 * static_cast<std::int64_t>(k);
    std::mt19937_64 rng(12345);
    for (std::size_t k = ids.size(); k > 1; --k) // Fisher-Yates with a fixed generator
        std::swap(ids[k - 1], ids[rng() % k]);
    std::vector<Particle> out;
    int k = 0;
    for (int ix = 0; ix < spec.nx; ++ix) {
        for (int iy = 0; iy < spec.ny; ++iy) {
            for (int iz = 0; iz < spec.nz; ++iz) {
                const std::int64_t id = ids[static_cast<std::size_t>(k++)];
                out.push_back({id,
                               {1e-3 * ix, 1e-3 * iy, 1e-3 * iz},
                               static_cast<std::int32_t>(id % 3),
                               1e-9 * (1.0 + static_cast<double>(id % 4)),
                               ix * spec.nranks / spec.nx});
            }
        }
    }
    return out;
}

inline std::vector<std::string> history_columns(const Spec& spec) {
    std::vector<std::string> c{"kinetic_energy", "strain_energy", "total_energy", "broken_bonds"};
    for (const std::string& b : spec.boundaries) {
        for (const char* s : {"_fx", "_fy", "_fz", "_ux", "_uy", "_uz", "_stress", "_strain"})
            c.push_back(b + s);
    }
    for (const std::string& p : spec.probes) {
        for (const char* s : {"_ux", "_uy", "_uz", "_vx", "_vy", "_vz"})
            c.push_back(p + s);
    }
    return c;
}

inline RunManifest manifest(const Spec& spec) {
    RunManifest m;
    m.model = "sample";
    m.nranks = spec.nranks;
    m.decomposition = {spec.nranks, 1, 1};
    m.threads = 1;
    m.particles = spec.particles();
    m.bonds = 0;
    m.dt = 1e-6;
    m.dt_critical = 2e-6;
    const int listed = spec.frames_listed < 0 ? spec.frames : spec.frames_listed;
    m.steps = step_of(std::max(listed - 1, 0));
    m.fields = spec.fields;
    for (int f = 0; f < listed; ++f)
        m.frames.push_back({f, step_of(f), time_of(f)});
    m.history_columns = history_columns(spec);
    m.status = spec.status;
    m.frames_written = spec.frames;
    m.started = "2024-01-01T00:00:00Z";
    if (spec.status != RunStatus::Running)
        m.finished = "2024-01-01T00:01:00Z";
    return m;
}

inline bool has(const Spec& spec, Field f) {
    return std::find(spec.fields.begin(), spec.fields.end(), f) != spec.fields.end();
}

// The frame file of `rank` at `frame` (ids ascending).
inline FrameData frame_data(const Spec& spec, int frame, int rank) {
    std::vector<Particle> mine;
    for (const Particle& p : particles(spec)) {
        if (p.rank == rank)
            mine.push_back(p);
    }
    std::sort(mine.begin(), mine.end(), [](const auto& a, const auto& b) { return a.id < b.id; });
    FrameData f;
    f.step = step_of(frame);
    f.time = time_of(frame);
    f.frame = frame;
    f.rank = rank;
    f.nranks = spec.nranks;
    for (const Particle& p : mine) {
        f.id.push_back(p.id);
        if (has(spec, Field::Displacement))
            f.displacement.push_back(displacement(p.id, frame));
        if (has(spec, Field::Velocity))
            f.velocity.push_back(velocity(p.id, frame));
        if (has(spec, Field::Strain))
            f.strain.push_back(strain_voigt(p.id, frame));
        if (has(spec, Field::Damage)) {
            f.damage.push_back(damage(p.id, frame));
            f.broken_bonds.push_back(broken_bonds(p.id, frame));
        }
    }
    return f;
}

inline GeometryData geometry_data(const Spec& spec, int rank) {
    std::vector<Particle> mine;
    for (const Particle& p : particles(spec)) {
        if (p.rank == rank)
            mine.push_back(p);
    }
    std::sort(mine.begin(), mine.end(), [](const auto& a, const auto& b) { return a.id < b.id; });
    GeometryData g;
    g.rank = rank;
    g.nranks = spec.nranks;
    for (const Particle& p : mine) {
        g.id.push_back(p.id);
        g.position.push_back(p.position);
        g.material.push_back(p.material);
        g.volume.push_back(p.volume);
    }
    return g;
}

inline std::string history_text(const Spec& spec) {
    const std::vector<std::string> columns = history_columns(spec);
    std::string text = "step,time";
    for (const std::string& c : columns)
        text += "," + c;
    text += "\n";
    for (int row = 0; row < spec.history_rows; ++row) {
        text += std::to_string(10 * row) + "," + std::to_string(1e-5 * row);
        for (std::size_t c = 0; c < columns.size(); ++c)
            text += "," + std::to_string(0.5 * row * row + static_cast<double>(c));
        text += "\n";
    }
    return text;
}

// Writes the whole results folder `dir` (created when missing).
inline void write(const std::filesystem::path& dir, const Spec& spec) {
    write_run_manifest(dir, manifest(spec));
    for (int r = 0; r < spec.nranks; ++r)
        write_geometry_h5(dir / geometry_file_name(r), geometry_data(spec, r));
    for (int f = 0; f < spec.frames; ++f) {
        for (int r = 0; r < spec.nranks; ++r)
            write_frame_h5(dir / frame_file_name(f, r), frame_data(spec, f, r));
    }
    if (spec.history)
        write_file_atomic(dir / "history.csv", history_text(spec));
}

} // namespace dlsm::sample
