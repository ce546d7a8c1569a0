#pragma once
// Per-rank result files written by the solver while it runs, and their names.
// Format and version: docs/FORMATS.md. Every file is written to "<name>.tmp" and renamed when
// closed, so a file with its final name is complete (what the daemon may ship).

#include <array>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "dlsm/model/model_config.hpp"

namespace dlsm {

inline constexpr int kFrameFormatVersion = 1;
inline constexpr int kGeometryFormatVersion = 1;
inline constexpr int kRunManifestVersion = 1;

// One output frame of the particles owned by one rank, ordered by global id ascending.
struct FrameData {
    std::int64_t step = 0;
    double time = 0; // s
    int frame = 0;   // frame index, 0-based, increasing with step
    int rank = 0;
    int nranks = 1;
    std::vector<std::int64_t> id;
    std::vector<Vec3> displacement; // m        (empty when not an output field)
    std::vector<Vec3> velocity;     // m/s      (empty when not an output field)
    std::vector<Sym6> strain;       // 1, Voigt (empty when not an output field)
    std::vector<float> damage;      // 1: broken bonds / initial bonds (empty when not a field)
    std::vector<std::int32_t> broken_bonds; // count, present with damage

    std::size_t size() const { return id.size(); }
};

// What write_frame_h5 writes: FrameData's fields as views, so that the solver writes its own
// arrays (the owned prefixes of u, v and ε) without copying them (a frame of 10^6 particles
// would otherwise hold 100 MB of copies while it is written).
struct FrameView {
    std::int64_t step = 0;
    double time = 0;
    int frame = 0;
    int rank = 0;
    int nranks = 1;
    std::span<const std::int64_t> id;
    std::span<const Vec3> displacement;
    std::span<const Vec3> velocity;
    std::span<const Sym6> strain;
    // Instead of `strain` (left empty): strain_rows(first, out) fills rows [first, first +
    // out.size()); the writer asks for them chunk by chunk and never holds the whole field.
    std::function<void(std::size_t, std::span<Sym6>)> strain_rows;
    std::span<const float> damage;
    std::span<const std::int32_t> broken_bonds;
    // Instead of `damage` and `broken_bonds` (left empty): damage_rows(first, damage, broken)
    // fills rows [first, first + damage.size()) of both (damage.size() == broken.size()),
    // chunk by chunk as strain_rows.
    std::function<void(std::size_t, std::span<float>, std::span<std::int32_t>)> damage_rows;

    std::size_t size() const { return id.size(); }
};
FrameView view_of(const FrameData& frame);

// "frames/frame_000012.rank_0003.h5" under the results folder.
std::filesystem::path frame_file_name(int frame, int rank);
// Parses a frame file name back to (frame, rank); nullopt for any other name.
std::optional<std::pair<int, int>> parse_frame_file_name(const std::string& file_name);

void write_frame_h5(const std::filesystem::path& path, const FrameView& frame);
void write_frame_h5(const std::filesystem::path& path, const FrameData& frame);
FrameData read_frame_h5(const std::filesystem::path& path); // throws Error(InvalidResult)

// Reference geometry of the particles owned by one rank (frames/geometry.rank_RRRR.h5, format
// "dlsm-geometry"): written once per run, before the first frame. Rows are in the order of the
// rank's frames: ids strictly ascending.
struct GeometryData {
    int rank = 0;
    int nranks = 1;
    std::vector<std::int64_t> id;       // global ids, strictly ascending, ≥ 0
    std::vector<Vec3> position;         // m: reference positions, finite
    std::vector<std::int32_t> material; // index into model.json's materials, ≥ 0
    std::vector<double> volume;         // m³: cell volume, finite and > 0

    std::size_t size() const { return id.size(); }
};

// "frames/geometry.rank_0003.h5" under the results folder.
std::filesystem::path geometry_file_name(int rank);
// Parses a geometry file name (with or without "frames/") back to its rank; nullopt for any
// other name (".tmp" names included).
std::optional<int> parse_geometry_file_name(const std::string& file_name);

// Same checks and atomic-rename contract as the frame files: the writer refuses inconsistent
// data with Error(Internal) and writes nothing; the reader throws Error(InvalidResult) naming
// the file and the dataset or attribute.
// GeometryData's fields as views (the solver writes its own arrays, as FrameView).
struct GeometryView {
    int rank = 0;
    int nranks = 1;
    std::span<const std::int64_t> id;
    std::span<const Vec3> position;
    std::span<const std::int32_t> material;
    std::span<const double> volume;
    // Instead of `volume` (left empty): volume_rows(first, out) fills rows [first, first +
    // out.size()), asked for chunk by chunk (a solver holding one volume for all particles).
    std::function<void(std::size_t, std::span<double>)> volume_rows;

    std::size_t size() const { return id.size(); }
};

void write_geometry_h5(const std::filesystem::path& path, const GeometryView& geometry);
void write_geometry_h5(const std::filesystem::path& path, const GeometryData& geometry);
GeometryData read_geometry_h5(const std::filesystem::path& path);

// run.json (format "dlsm-run", version 1) in the results folder: docs/FORMATS.md, "The results
// folder".
enum class RunStatus { Running, Completed, Interrupted, Failed };
const char* to_string(RunStatus status); // "running", "completed", "interrupted", "failed"

// One entry of run.json's `frames`: a frame the run will write.
struct RunFrame {
    int frame = 0;         // frame index, 0-based
    std::int64_t step = 0; // time step of the frame
    double time = 0;       // s: simulated time
};

struct RunManifest {
    std::string model;                         // the model's name
    int nranks = 1;                            // MPI ranks (files per frame)
    std::array<int, 3> decomposition{1, 1, 1}; // process grid; product == nranks
    int threads = 1;                           // OpenMP threads per rank
    std::int64_t particles = 0;                // global particle count
    std::int64_t bonds = 0;                    // global bond count
    double dt = 0;                             // s: time step used
    double dt_critical = 0;                    // s: stability limit
    std::int64_t steps = 0;                    // total steps of the run
    std::vector<Field> fields;                 // fields present in frame files
    std::vector<RunFrame> frames;              // every frame the run will write, in order
    std::vector<std::string> history_columns;  // columns of history.csv after step,time
    RunStatus status = RunStatus::Running;
    int frames_written = 0;              // frames complete on every rank
    std::string started;                 // UTC ISO-8601
    std::optional<std::string> finished; // UTC ISO-8601; absent while running
    std::optional<std::string> message;  // for Failed: the error

    bool has_field(Field f) const;
};

// Reads and checks `results_dir`/run.json: Error(Io) when it cannot be read, Error(InvalidResult)
// "…/run.json: <what>" for invalid JSON, a missing key or a value of the wrong type or range, a
// foreign file ("not a dlsm run manifest (format = …)") or a newer version ("format version 2
// is newer than the newest supported version 1"). Unknown keys are ignored. In `fields`,
// "broken_bonds" is accepted next to "damage" (it is implied by it) and dropped.
RunManifest read_run_manifest(const std::filesystem::path& results_dir);
// Writes `results_dir`/run.json atomically (write_file_atomic); Error(Internal) for a manifest
// that read_run_manifest would refuse (nothing written then).
void write_run_manifest(const std::filesystem::path& results_dir, const RunManifest& manifest);

// For whoever launched dlsm-solve (`dlsm run`, dlsmd's backends), once the solver has ended
// without recording its end itself (a rank killed, a node lost, a wall-time limit): a run.json
// that still says "running" becomes `status` (Failed or Interrupted) with `message` and the
// time now; every other field is kept. Returns true when run.json was changed; false when there
// is none, it records an end already, or it cannot be read (then it is left as it is). Throws
// Error(Io) when the new run.json cannot be written (the old one is then intact).
bool record_run_end(const std::filesystem::path& results_dir, RunStatus status,
                    const std::string& message);

} // namespace dlsm
