#include "dlsm/driver/solve.hpp"

#include <fcntl.h>
#include <omp.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <functional>
#include <iostream>
#include <limits>
#include <span>
#include <sstream>
#include <unordered_map>

#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include "dlsm/base/error.hpp"
#include "dlsm/base/fd.hpp"
#include "dlsm/base/hash.hpp"
#include "dlsm/base/solver_exit.hpp"
#include "dlsm/base/time.hpp"
#include "dlsm/model/model_data.hpp"
#include "dlsm/model/partition.hpp"
#include "dlsm/physics/local_model.hpp"
#include "dlsm/physics/preflight.hpp"
#include "dlsm/physics/simulation.hpp"
#include "dlsm/results/checkpoint.hpp"
#include "dlsm/results/result_files.hpp"

namespace dlsm::driver {

namespace fs = std::filesystem;
using physics::Comm;

namespace {

volatile std::sig_atomic_t g_stop = 0;

constexpr std::int64_t kSignalCheckInterval = 10; // steps between collective stop checks

int exit_code_of(const Error& e) {
    switch (e.code()) {
    case ErrorCode::InvalidConfig:
    case ErrorCode::InvalidModel:
    case ErrorCode::Unstable:
        return kSolveBadInput;
    default:
        return kSolveFailed;
    }
}

// Runs `fn` on every rank (or only on rank 0); if it throws on any rank, the lowest failing rank
// reports the message and every rank gets the same nonzero status. Collective.
struct Outcome {
    int code = 0;
    std::string message;
};

Outcome collective(Comm& comm, bool rank0_only, const std::function<void()>& fn) {
    Outcome mine;
    if (!rank0_only || comm.rank() == 0) {
        try {
            fn();
        } catch (const Error& e) {
            mine = {exit_code_of(e), e.what()};
        } catch (const std::exception& e) {
            mine = {kSolveFailed, e.what()};
        }
    }
    std::int64_t code = mine.code;
    comm.max(&code, 1);
    if (code == 0)
        return {};
    const double me = mine.code ? double(comm.rank()) : 1e18;
    const double reporter = comm.min_of(me);
    if (double(comm.rank()) == reporter) {
        std::cerr << "dlsm-solve: error: " << mine.message << std::endl;
    }
    return {int(code), mine.message};
}

// An error `collective` has already reported on stderr (the step loop records it in run.json
// without printing it again); every rank throws it alike.
struct Reported : std::runtime_error {
    using std::runtime_error::runtime_error;
};

[[noreturn]] void throw_reported(const Outcome& o) {
    throw Reported(o.message);
}

// Rank 0's append-only text files (history.csv, progress.jsonl), written with write(2): an
// append that fails (ENOSPC, EIO) throws Error(Io) "<path>: cannot write: <strerror>" and is
// undone (the file truncated back to its last whole append), so the file never holds part of a
// row; close() fsyncs, so a file the run reports complete is on the disk.
class TextOutput {
public:
    // Creates or truncates `path`, or (append) opens it for appending.
    void open(const fs::path& path, bool append) {
        path_ = path;
        fd_.reset(::open(path.c_str(),
                         O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC | (append ? 0 : O_TRUNC), 0644));
        if (!fd_)
            fail("cannot open", errno);
        size_ = ::lseek(fd_.get(), 0, SEEK_END);
        if (size_ < 0)
            fail("cannot seek", errno);
    }
    void append(std::string_view text) {
        try {
            write_all(fd_.get(), text.data(), text.size(), path_.string() + ": cannot write");
        } catch (const Error&) {
            (void)::ftruncate(fd_.get(), size_); // (best effort: the write error is the news)
            throw;
        }
        size_ += off_t(text.size());
    }
    void close() {
        if (!fd_)
            return;
        if (::fsync(fd_.get()) != 0)
            fail("cannot fsync", errno);
        if (::close(fd_.release()) != 0)
            fail("cannot close", errno);
    }

private:
    [[noreturn]] void fail(const char* what, int err) const {
        throw Error(ErrorCode::Io, path_.string() + ": " + what + ": " + std::strerror(err));
    }
    fs::path path_;
    UniqueFd fd_;
    off_t size_ = 0; // bytes of whole appends
};

// Rank 0's room for run.json's last rewrite: a file of `bytes` allocated in the results folder
// (".reserve", never streamed or merged) when the run starts, freed when run.json is written
// for the last time, or first when that write fails, so that a disk filled by the run's own
// frames (or by anything else) still takes the run.json that says "failed" and why. Best effort:
// a disk already too full for the reserve runs without one.
class SpaceReserve {
public:
    void allocate(const fs::path& path, off_t bytes) {
        release();
        UniqueFd fd(::open(path.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0600));
        if (!fd)
            return;
        path_ = path;
        if (::posix_fallocate(fd.get(), 0, bytes) != 0 || ::fsync(fd.get()) != 0)
            release();
    }
    // Frees the room; false when there was none.
    bool release() {
        if (path_.empty())
            return false;
        std::error_code ec;
        fs::remove(path_, ec);
        path_.clear();
        return true;
    }

private:
    fs::path path_;
};

std::string format_number(double x) {
    char buf[40];
    std::snprintf(buf, sizeof buf, "%.17g", x);
    return buf;
}

// Moves the partition's columns into the LocalModel (no second copy at the set-up peak). The
// bond columns were condensed while p was read (read_partition_h5 with sinks; p's left empty):
// `bonds` holds them (partners, direction indices into `directions`, materials).
physics::LocalModel to_local_model(PartitionData&& p, const ModelConfig& config,
                                   physics::LocalModel&& bonds) {
    physics::LocalModel m = std::move(bonds);
    m.gid = std::move(p.id);
    m.x0 = std::move(p.position);
    m.volume = std::move(p.volume);
    m.radius = std::move(p.radius);
    m.material = std::move(p.material);
    m.bond_offset.assign(p.bond_offset.begin(), p.bond_offset.end());
    m.global_bounds = p.global_bounds;
    m.subdomain = physics::make_subdomain(config, p.global_bounds, p.decomposition, p.coords);
    m.global_particles = p.global_particles;
    m.global_bonds = p.global_bonds;
    m.measured_alpha = p.measured_alpha;
    return m;
}

// The sinks read_partition_h5 hands the bond columns to: partners as differences to the
// owner's id while they fit 32 bits (else as ids), vectors as indices into the distinct
// directions, materials as indices ≤ 65535 (Error(InvalidModel) naming a value outside); the
// three in packed columns (16 bits, or none for one material, where the values allow).
BondSinks condensing_sinks(const std::filesystem::path& file, physics::LocalModel& m,
                           physics::DirectionTable& table) {
    BondSinks s;
    s.partner = [&m, owner = std::size_t(0)](const PartitionData& p, std::size_t first,
                                             std::span<const std::int64_t> chunk) mutable {
        if (first == 0)
            m.bond_partner_delta.reserve(std::size_t(p.bond_offset.back()));
        for (std::size_t c = 0; c < chunk.size(); ++c) {
            while (std::int64_t(first + c) >= p.bond_offset[owner + 1])
                ++owner;
            m.append_partner(p.id[owner], chunk[c], p.bond_offset, p.id,
                             std::size_t(p.bond_offset.back()));
        }
    };
    s.vector = [&m, &table](const PartitionData& p, std::size_t first,
                            std::span<const Vec3> chunk) {
        if (first == 0)
            m.bond_direction.reserve(std::size_t(p.bond_offset.back()));
        for (const Vec3& d : chunk)
            m.bond_direction.push_back(table.index_of(d));
    };
    s.material = [&m, file](const PartitionData& p, std::size_t first,
                            std::span<const std::int32_t> chunk) {
        if (first == 0)
            m.bond_material.reserve(std::size_t(p.bond_offset.back()));
        for (std::size_t c = 0; c < chunk.size(); ++c) {
            if (chunk[c] < 0 || chunk[c] > 65535) {
                throw Error(ErrorCode::InvalidModel,
                            file.string() + ": /bond_material of bond copy " +
                                std::to_string(first + c) + " is " + std::to_string(chunk[c]) +
                                ", not in 0 .. 65535");
            }
            m.bond_material.push_back(std::uint32_t(chunk[c]));
        }
    };
    return s;
}

// Takes m's particle and partner columns (moved out, or released once converted); its bond
// vectors, materials and partner differences stay in m for write_partition's sources (the
// partition's are written from them chunk by chunk). So m is an lvalue: only part of it moves.
PartitionData to_partition(physics::LocalModel& m, int rank, int nranks,
                           const std::array<int, 3>& dims, const std::string& fingerprint,
                           std::vector<std::array<std::int64_t, 2>>&& needs) {
    PartitionData p;
    p.rank = rank;
    p.nranks = nranks;
    p.decomposition = dims;
    p.coords = m.subdomain.coords;
    p.model_fingerprint = fingerprint;
    p.subdomain_lo = m.subdomain.lo;
    p.subdomain_hi = m.subdomain.hi;
    p.global_bounds = m.global_bounds;
    p.global_particles = m.global_particles;
    p.global_bonds = m.global_bonds;
    p.measured_alpha = m.measured_alpha;
    p.bond_offset.assign(m.bond_offset.begin(), m.bond_offset.end());
    // (partners held as differences stay in m: write_partition's source expands them)
    p.bond_partner = std::move(m.bond_partner);
    std::vector<std::uint32_t>().swap(m.bond_offset);
    p.id = std::move(m.gid);
    p.position = std::move(m.x0);
    p.volume = std::move(m.volume);
    p.radius = std::move(m.radius);
    p.material = std::move(m.material);
    p.ghost_needs = std::move(needs);
    return p;
}

// Rank 0: cuts the model into `dims` and writes the partition folder (one rank's columns at a
// time: each rank's part is released once written).
void write_partition(const fs::path& model_dir, const Model& model, const std::array<int, 3>& dims,
                     const std::string& fingerprint) {
    const int nranks = dims[0] * dims[1] * dims[2];
    const fs::path dir = model_dir / partition_dir_name(dims);
    auto cut = physics::cut_model(model.config, model.data, dims);
    fs::create_directories(dir);
    fs::remove(dir / "partition.json"); // the index goes last: a half-written cut is not used
    for (int r = 0; r < nranks; ++r) {
        physics::LocalModel& m = cut.ranks[r];
        const PartitionData p =
            to_partition(m, r, nranks, dims, fingerprint, std::move(cut.ghost_needs[r]));
        BondSources sources;
        if (!m.bond_partner_delta.empty()) {
            // the ids of copies [first, first + out.size()): owner id + difference
            sources.partner = [&m, &p](std::size_t first, std::span<std::int64_t> out) {
                const auto at = std::int64_t(first);
                std::size_t row =
                    std::size_t(std::upper_bound(p.bond_offset.begin(), p.bond_offset.end(), at) -
                                p.bond_offset.begin()) -
                    1;
                for (std::size_t c = 0; c < out.size(); ++c) {
                    while (at + std::int64_t(c) >= p.bond_offset[row + 1])
                        ++row;
                    out[c] = p.id[row] + m.bond_partner_delta[first + c];
                }
            };
        }
        sources.vector = [&m](std::size_t first, std::span<Vec3> out) {
            for (std::size_t c = 0; c < out.size(); ++c)
                out[c] = m.bond_vector(first + c);
        };
        sources.material = [&m](std::size_t first, std::span<std::int32_t> out) {
            for (std::size_t c = 0; c < out.size(); ++c)
                out[c] = m.bond_material[first + c];
        };
        write_partition_h5(dir / partition_file_name(r), p, sources);
        m = physics::LocalModel{};
    }
    write_partition_index(dir, PartitionIndex{nranks, dims, fingerprint});
}

bool partition_matches(const fs::path& dir, const std::array<int, 3>& dims,
                       const std::string& fingerprint, bool& exists) {
    exists = fs::exists(dir / "partition.json");
    if (!exists)
        return false;
    const PartitionIndex idx = read_partition_index(dir);
    return idx.decomposition == dims && idx.model_fingerprint == fingerprint;
}

// ---------------------------------------------------------------------------------------------

// The partner global ids of a rank's bond copies, asked for in ascending copy order (the
// checkpoint's column, chunk by chunk), through Bonds::row.
class PartnerIds {
public:
    PartnerIds(const physics::Particles& p, const physics::Bonds& b) : particles_(p), bonds_(b) {
        if (p.n_owned > 0)
            row_ = b.row(0, scratch_);
    }
    std::int64_t operator()(std::size_t k) {
        while (k >= bonds_.offset[owner_ + 1])
            row_ = bonds_.row(++owner_, scratch_);
        return particles_.gid[std::size_t(row_.partner[k - bonds_.offset[owner_]])];
    }

private:
    const physics::Particles& particles_;
    const physics::Bonds& bonds_;
    std::size_t owner_ = 0;
    physics::Bonds::RowScratch scratch_;
    physics::Bonds::Row row_{};
};

class Run {
public:
    Run(const SolveOptions& o, Comm& c) : opt_(o), comm_(c) {}
    int execute();

private:
    int setup();
    void prepare_results();
    void write_frame(int frame);
    void append_history(const physics::HistoryRow& row);
    void progress(std::int64_t step);
    std::string progress_line(std::int64_t step, double ke, std::int64_t broken) const;
    void checkpoint(std::int64_t step);
    void restore();
    void check_checkpoint_fits(const CheckpointIndex& idx) const;
    std::vector<RunFrame> plan_frames() const;
    bool records_history(std::int64_t n) const; // step n's history row is written
    void start_manifest(const std::vector<RunFrame>& frames);
    void open_outputs();
    void log_start();
    int step_loop(const std::vector<RunFrame>& frames);
    void log_completion();
    int finish(RunStatus status, const std::string& message = {});
    FrameView frame_view(int frame) const;

    SolveOptions opt_;
    Comm& comm_;
    ModelConfig config_;
    std::string fingerprint_;
    std::array<int, 3> dims_{1, 1, 1};
    std::unique_ptr<physics::Simulation> sim_;
    std::int64_t global_particles_ = 0, global_bonds_ = 0;
    std::int64_t steps_ = 0, first_step_ = 0;
    RunManifest manifest_;
    TextOutput history_, progress_; // rank 0's
    SpaceReserve reserve_;          // rank 0's
    std::chrono::steady_clock::time_point loop_start_;
    double step_seconds_ = 0; // s: wall time inside Simulation::step on rank 0 (no I/O)
    // The elastic phase: the steps up to and including the first history row that counts a
    // broken bond (-1: no row has yet), and step_seconds_ at its end. Found from the rows (global
    // sums already), so its resolution is the history interval; bench/models/run.sh reads it.
    std::int64_t first_break_row_ = -1;
    double elastic_seconds_ = 0;
    std::int64_t last_checkpoint_ = -1;
};

int Run::setup() {
    const int nranks = comm_.size();
    // 1. The configuration on every rank; the particle data only where needed.
    if (auto o = collective(comm_, false,
                            [&] {
                                config_ = load_model_config(opt_.model_dir / kModelJson);
                                fingerprint_ = model_fingerprint(opt_.model_dir);
                            });
        o.code) {
        return o.code;
    }
    // 2. The process grid and its partition (cut by rank 0 when missing).
    std::vector<std::int64_t> dims(3, 0);
    if (auto o = collective(
            comm_, true,
            [&] {
                std::array<int, 3> d{};
                if (opt_.decomposition) {
                    d = *opt_.decomposition;
                    if (d[0] * d[1] * d[2] != nranks) {
                        throw Error(ErrorCode::InvalidConfig,
                                    "--decomp " + std::to_string(d[0]) + "x" +
                                        std::to_string(d[1]) + "x" + std::to_string(d[2]) +
                                        " has " + std::to_string(d[0] * d[1] * d[2]) +
                                        " subdomains but the run has " + std::to_string(nranks) +
                                        " ranks");
                    }
                }
                bool exists = false;
                if (!opt_.decomposition) {
                    // Auto: reuse a partition of this model for nranks if there is one.
                    const fs::path root = opt_.model_dir / "partition";
                    if (fs::is_directory(root)) {
                        for (const auto& entry : fs::directory_iterator(root)) {
                            if (!fs::exists(entry.path() / "partition.json"))
                                continue;
                            const auto idx = read_partition_index(entry.path());
                            if (idx.nranks == nranks && idx.model_fingerprint == fingerprint_) {
                                d = idx.decomposition;
                                break;
                            }
                        }
                    }
                }
                if (d[0] == 0) {
                    const Model model = load_model(opt_.model_dir);
                    d = physics::choose_grid(nranks, bounds_of(model.data.particles),
                                             model.config.domain,
                                             1.5 * model.config.lattice.spacing);
                    write_partition(opt_.model_dir, model, d, fingerprint_);
                } else {
                    const fs::path dir = opt_.model_dir / partition_dir_name(d);
                    if (!partition_matches(dir, d, fingerprint_, exists)) {
                        if (exists) {
                            throw Error(ErrorCode::InvalidModel,
                                        dir.string() +
                                            " was cut from another version of the model; "
                                            "recut it with `dlsm-solve cut " +
                                            opt_.model_dir.string() + " --ranks " +
                                            std::to_string(nranks) + " --force`");
                        }
                        const Model model = load_model(opt_.model_dir);
                        write_partition(opt_.model_dir, model, d, fingerprint_);
                    }
                }
                for (int k = 0; k < 3; ++k)
                    dims[k] = d[k];
            });
        o.code) {
        return o.code;
    }
    comm_.max(dims.data(), 3);
    dims_ = {int(dims[0]), int(dims[1]), int(dims[2])};

    // 3. The results folder checked and prepared (before anything is written into it).
    if (auto o = collective(comm_, false, [&] { prepare_results(); }); o.code)
        return o.code;

    // 4. Each rank reads its own partition, writes its reference geometry and builds its part of
    // the system (collective).
    if (auto o = collective(
            comm_, false,
            [&] {
                const fs::path file =
                    opt_.model_dir / partition_dir_name(dims_) / partition_file_name(comm_.rank());
                // The partition's columns move into the LocalModel, which the Simulation consumes
                // (it releases the bond columns once it has its own arrays): the set-up peak.
                physics::LocalModel local;
                {
                    // The bond columns are condensed chunk by chunk as they are read (never all
                    // held at once): partners as 32-bit differences, the 24-byte vectors as 4-byte
                    // indices into the distinct directions, materials as 16-bit indices.
                    physics::LocalModel bonds;
                    physics::DirectionTable table(bonds.directions);
                    PartitionData part =
                        read_partition_h5(file, condensing_sinks(file, bonds, table));
                    if (part.rank != comm_.rank() || part.nranks != nranks ||
                        part.model_fingerprint != fingerprint_) {
                        throw Error(ErrorCode::InvalidModel,
                                    file.string() + " does not belong to this run");
                    }
                    global_particles_ = part.global_particles;
                    global_bonds_ = part.global_bonds;
                    local = to_local_model(std::move(part), config_, std::move(bonds));
                }
                // The reference geometry of the owned particles, from the model: the Simulation
                // then need not keep the positions (the step does not read them, but for the
                // contact search), which it would hold next to its state arrays.
                GeometryView g;
                g.rank = comm_.rank();
                g.nranks = comm_.size();
                g.id = local.gid;
                g.position = local.x0;
                g.material = local.material;
                g.volume = local.volume;
                write_geometry_h5(opt_.results_dir / geometry_file_name(comm_.rank()), g);
                physics::SetupOptions options;
                options.keep_reference_positions = false;
                sim_ = std::make_unique<physics::Simulation>(config_, std::move(local), comm_,
                                                             options);
                // (Δt has the same bits on every rank: all ranks refuse or accept alike)
                steps_ = physics::run_steps(config_, sim_->time_step());
            });
        o.code) {
        return o.code;
    }
    return 0;
}

void Run::prepare_results() {
    const fs::path& dir = opt_.results_dir;
    if (comm_.rank() == 0) {
        const bool has_run = fs::exists(dir / "run.json");
        if (has_run && !opt_.restart && !opt_.force) {
            const auto old = read_run_manifest(dir);
            throw Error(ErrorCode::InvalidConfig,
                        dir.string() + " already holds a run of model \"" + old.model +
                            "\" (status " + to_string(old.status) +
                            "); use --force to replace it or --restart to continue it");
        }
        if (opt_.restart && !has_run) {
            throw Error(ErrorCode::InvalidConfig,
                        dir.string() + " holds no run to restart (no run.json)");
        }
        // A restart this run cannot make is refused here, before the set-up writes anything
        // into the folder (the geometry files of step 4 would otherwise be replaced by this
        // layout's, and the stored run would no longer merge).
        if (opt_.restart)
            check_checkpoint_fits(read_checkpoint_index(dir));
        if (opt_.force && !opt_.restart) {
            for (const char* name :
                 {"frames", "checkpoint", "history.csv", "progress.jsonl", "run.json"}) {
                fs::remove_all(dir / name);
            }
        }
        fs::create_directories(dir / "frames");
        fs::create_directories(dir / "checkpoint");
    }
}

// The frame's fields as views of the simulation's arrays (owned particles are the first n
// entries); strain (normal springs only), damage and broken-bond counts as row functions.
FrameView Run::frame_view(int frame) const {
    const auto& p = sim_->particles();
    const auto& b = sim_->bonds();
    const std::size_t n = p.n_owned;
    FrameView f;
    f.step = sim_->step_index();
    f.time = sim_->time();
    f.frame = frame;
    f.rank = comm_.rank();
    f.nranks = comm_.size();
    f.id = std::span(p.gid).first(n);
    for (Field field : config_.output.fields) {
        switch (field) {
        case Field::Displacement:
            f.displacement = std::span(p.u).first(n);
            break;
        case Field::Velocity:
            f.velocity = std::span(p.v).first(n);
            break;
        case Field::Strain:
            if (sim_->strain_stored()) {
                f.strain = std::span(p.strain).first(n);
            } else {
                f.strain_rows = [this](std::size_t first, std::span<Sym6> out) {
                    sim_->strain_rows(first, out);
                };
            }
            break;
        case Field::Damage:
            // (row by row as the frame is written: no per-particle copy)
            f.damage_rows = [&b](std::size_t first, std::span<float> damage,
                                 std::span<std::int32_t> broken) {
                for (std::size_t r = 0; r < damage.size(); ++r) {
                    const std::size_t i = first + r;
                    std::int32_t count = 0;
                    for (std::uint32_t k = b.offset[i]; k < b.offset[i + 1]; ++k) {
                        if (b.state[k] != physics::kIntact)
                            ++count;
                    }
                    broken[r] = count;
                    const auto initial =
                        b.offset[i + 1] -
                        b.offset[i]; // copies are never removed: the bonds at t = 0
                    damage[r] = initial > 0 ? float(double(count) / double(initial)) : 0.0f;
                }
            };
            break;
        }
    }
    return f;
}

void Run::write_frame(int frame) {
    // ε^n of the frame: stored by update_strain, or (normal springs only) computed row by row
    // as the frame is written from the ghosts' forwarded u.
    if (sim_->strain_stored()) {
        sim_->update_strain();
    } else {
        sim_->prepare_strain_rows();
    }
    if (auto o =
            collective(comm_, false,
                       [&] {
                           write_frame_h5(opt_.results_dir / frame_file_name(frame, comm_.rank()),
                                          frame_view(frame));
                       });
        o.code) {
        throw_reported(o);
    }
    if (auto o = collective(comm_, true,
                            [&] {
                                manifest_.frames_written = frame + 1;
                                write_run_manifest(opt_.results_dir, manifest_);
                            });
        o.code) {
        throw_reported(o);
    }
}

// Collective (rank 0 writes).
void Run::append_history(const physics::HistoryRow& row) {
    if (auto o = collective(comm_, true,
                            [&] {
                                std::string line =
                                    std::to_string(row.step) + "," + format_number(row.time);
                                for (double v : row.values)
                                    line += "," + format_number(v);
                                line += '\n';
                                history_.append(line);
                            });
        o.code) {
        throw_reported(o);
    }
}

void Run::progress(std::int64_t step) {
    const double ke = sim_->kinetic_energy_half_step();
    const std::int64_t broken = sim_->broken_bonds();
    std::string line;
    if (auto o = collective(comm_, true,
                            [&] {
                                line = progress_line(step, ke, broken);
                                progress_.append(line + '\n');
                            });
        o.code) {
        throw_reported(o);
    }
    if (comm_.rank() == 0 && !opt_.quiet)
        std::cout << line << std::endl;
}

// Rank 0: the progress line of step `step` (JSON, no newline).
std::string Run::progress_line(std::int64_t step, double ke, std::int64_t broken) const {
    const double wall =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - loop_start_).count();
    const double done = double(step - first_step_);
    const double rate = wall > 0 ? double(global_particles_) * done / wall : 0.0;
    const double eta = done > 0 ? wall / done * double(steps_ - step) : 0.0;
    nlohmann::json j{{"step", step},
                     {"steps", steps_},
                     {"time", double(step) * sim_->dt()},
                     {"fraction", double(step) / double(steps_)},
                     {"wall", wall},
                     {"particle_steps_per_s", rate},
                     {"eta", eta},
                     {"kinetic_energy", ke},
                     {"broken_bonds", broken}};
    return j.dump();
}

void Run::checkpoint(std::int64_t step) {
    const auto& p = sim_->particles();
    const auto& b = sim_->bonds();
    const auto& c = sim_->contacts();
    const std::size_t n = p.n_owned;
    CheckpointView d; // views of the simulation's arrays (owned entries first)
    d.step = step;
    d.dt = sim_->dt();
    d.rank = comm_.rank();
    d.nranks = comm_.size();
    d.decomposition = dims_;
    d.model_fingerprint = fingerprint_;
    std::int64_t broken = 0;
    for (auto s : b.state)
        broken += s != physics::kIntact;
    d.broken_copies = broken;
    d.id = std::span(p.gid).first(n);
    d.u = std::span(p.u).first(n);
    d.v = std::span(p.v).first(n);
    // The per-copy columns go to the file chunk by chunk from the simulation's arrays (never
    // copied whole: 24 bytes per bond copy).
    CheckpointBondSources bonds;
    bonds.rows = b.size();
    PartnerIds partner_id(p, b);
    bonds.partner = [&](std::size_t first, std::span<std::int64_t> out) {
        for (std::size_t c = 0; c < out.size(); ++c)
            out[c] = partner_id(first + c);
    };
    bonds.state = [&](std::size_t first, std::span<std::int32_t> out) {
        for (std::size_t c = 0; c < out.size(); ++c)
            out[c] = b.state[first + c];
    };
    // (D_n ≡ 0 and D_s ≡ 0 when not stored)
    bonds.damage_n = [&](std::size_t first, std::span<double> out) {
        for (std::size_t c = 0; c < out.size(); ++c)
            out[c] = b.damage_n.empty() ? 0.0 : b.damage_n[first + c];
    };
    bonds.damage_s = [&](std::size_t first, std::span<double> out) {
        for (std::size_t c = 0; c < out.size(); ++c)
            out[c] = b.damage_s.empty() ? 0.0 : b.damage_s[first + c];
    };
    d.bond_slip = b.slip;
    d.contacts_built_step = c.built_step;
    // (the file's wider integer types: copies, 8 bytes per particle and 12 per contact)
    const std::vector<std::int64_t> contact_offset(c.offset.begin(), c.offset.end());
    std::vector<std::array<std::int32_t, 3>> contact_image;
    contact_image.reserve(c.partner_image.size());
    for (const auto& img : c.partner_image)
        contact_image.push_back({img[0], img[1], img[2]});
    d.contact_offset = contact_offset;
    d.contact_partner = c.partner_gid;
    d.contact_image = contact_image;
    d.contact_slip = c.slip;
    d.contact_u_at_build = c.u_at_build;
    const fs::path name = checkpoint_file_name(step, comm_.rank());
    if (auto o = collective(comm_, false,
                            [&] { write_checkpoint_h5(opt_.results_dir / name, d, &bonds); });
        o.code) {
        throw_reported(o);
    }
    // Every rank's file is complete: rank 0 commits the index, then removes older checkpoints.
    if (auto o = collective(
            comm_, true,
            [&] {
                CheckpointIndex idx{step, comm_.size(), dims_, sim_->dt(), fingerprint_, {}};
                for (int r = 0; r < comm_.size(); ++r) {
                    const fs::path rel = checkpoint_file_name(step, r);
                    const fs::path abs = opt_.results_dir / rel;
                    idx.files.push_back(
                        {rel.string(), std::int64_t(fs::file_size(abs)), sha256_file(abs)});
                }
                write_checkpoint_index(opt_.results_dir, idx);
                const std::string keep =
                    checkpoint_file_name(step, 0).filename().string().substr(0, 17);
                for (const auto& e : fs::directory_iterator(opt_.results_dir / "checkpoint")) {
                    const std::string fn = e.path().filename().string();
                    if (fn.rfind("ckpt_", 0) == 0 && fn.rfind(keep, 0) != 0)
                        fs::remove(e.path());
                }
            });
        o.code) {
        throw_reported(o);
    }
    last_checkpoint_ = step;
}

// The checkpoint `idx` belongs to this model and this run's layout (ranks and process grid).
void Run::check_checkpoint_fits(const CheckpointIndex& idx) const {
    if (idx.model_fingerprint != fingerprint_) {
        throw Error(ErrorCode::InvalidModel,
                    "the checkpoint was made from another version of the model");
    }
    if (idx.nranks != comm_.size() || idx.decomposition != dims_) {
        throw Error(ErrorCode::InvalidConfig, "the checkpoint was written by " +
                                                  std::to_string(idx.nranks) + " ranks as " +
                                                  std::to_string(idx.decomposition[0]) + "x" +
                                                  std::to_string(idx.decomposition[1]) + "x" +
                                                  std::to_string(idx.decomposition[2]) +
                                                  "; restart with the same ranks and --decomp");
    }
}

void Run::restore() {
    CheckpointIndex idx;
    if (auto o = collective(comm_, true,
                            [&] {
                                idx = read_checkpoint_index(opt_.results_dir);
                                check_checkpoint_fits(idx);
                                if (idx.dt != sim_->dt()) {
                                    throw Error(ErrorCode::InvalidModel,
                                                "the checkpoint's time step differs");
                                }
                            });
        o.code) {
        throw Error(o.code == kSolveBadInput ? ErrorCode::InvalidConfig : ErrorCode::InvalidResult,
                    o.message);
    }
    std::vector<std::int64_t> step(1, comm_.rank() == 0 ? idx.step : 0);
    comm_.max(step.data(), 1);
    if (auto o = collective(
            comm_, false,
            [&] {
                const auto& p = sim_->particles();
                const auto& b = sim_->bonds();
                const std::size_t n = p.n_owned;
                // The per-copy columns arrive chunk by chunk, in file order: every partner is
                // checked before any state is taken over (a checkpoint that does not match changes
                // nothing that the failed restart would keep).
                CheckpointBondSinks sinks;
                std::size_t partners = 0;
                PartnerIds partner_id(p, b);
                auto mismatch = [] {
                    throw Error(ErrorCode::InvalidResult,
                                "the checkpoint does not match this rank's part");
                };
                sinks.partner = [&](const CheckpointData& d, std::size_t first,
                                    std::span<const std::int64_t> chunk) {
                    if (d.id.size() != n || first + chunk.size() > b.size())
                        mismatch();
                    for (std::size_t c = 0; c < chunk.size(); ++c) {
                        if (chunk[c] != partner_id(first + c)) {
                            throw Error(ErrorCode::InvalidResult, "checkpoint bond order differs");
                        }
                    }
                    partners = first + chunk.size();
                };
                sinks.state = [&](const CheckpointData&, std::size_t first,
                                  std::span<const std::int32_t> chunk) {
                    if (partners != b.size())
                        mismatch();
                    for (std::size_t c = 0; c < chunk.size(); ++c) {
                        if (chunk[c] < 0 || chunk[c] > physics::kBroken) {
                            throw Error(ErrorCode::InvalidResult,
                                        "checkpoint bond state " + std::to_string(chunk[c]) +
                                            " of bond copy " + std::to_string(first + c) +
                                            " is not 0, 1 or 2");
                        }
                    }
                    sim_->restore_bond_states(first, chunk);
                };
                sinks.damage_n = [&](const CheckpointData&, std::size_t first,
                                     std::span<const double> chunk) {
                    sim_->restore_damage_n(first, chunk);
                };
                sinks.damage_s = [&](const CheckpointData&, std::size_t first,
                                     std::span<const double> chunk) {
                    sim_->restore_damage_s(first, chunk);
                };
                const CheckpointData d = read_checkpoint_h5(
                    opt_.results_dir / checkpoint_file_name(step[0], comm_.rank()), sinks);
                if (d.id.size() != n || partners != b.size() || d.step != step[0])
                    mismatch();
                for (std::size_t i = 0; i < n; ++i) {
                    if (d.id[i] != p.gid[i]) {
                        throw Error(ErrorCode::InvalidResult, "checkpoint particle order differs");
                    }
                }
                physics::RestartState state;
                state.step = step[0];
                state.u = d.u;
                state.v = d.v;
                state.bond_slip = d.bond_slip;
                state.contacts_built_step = d.contacts_built_step;
                state.contact_offset = d.contact_offset;
                state.contact_partner = d.contact_partner;
                state.contact_image = d.contact_image;
                state.contact_slip = d.contact_slip;
                state.contact_u_at_build = d.contact_u_at_build;
                sim_->restore(state);
            });
        o.code) {
        throw Error(ErrorCode::InvalidResult, o.message);
    }
    first_step_ = step[0];
    last_checkpoint_ = step[0];
}

// Collective (rank 0 writes): run.json's final status. Never throws: a run.json that cannot be
// written is reported on stderr and returns kSolveFailed on every rank (0: written).
int Run::finish(RunStatus status, const std::string& message) {
    const Outcome o = collective(comm_, true, [&] {
        manifest_.status = status;
        manifest_.finished = utc_now_seconds();
        if (!message.empty())
            manifest_.message = message;
        try {
            write_run_manifest(opt_.results_dir, manifest_);
        } catch (const Error&) {
            if (!reserve_.release()) // the disk full: the reserve's room, then again
                throw;
            write_run_manifest(opt_.results_dir, manifest_);
        }
        reserve_.release();
    });
    return o.code ? kSolveFailed : 0;
}

// Frames: steps 0, k·frame_interval, and the last step.
std::vector<RunFrame> Run::plan_frames() const {
    std::vector<RunFrame> frames;
    const std::int64_t fi = config_.output.frame_interval;
    for (std::int64_t s = 0; s < steps_; s += (fi > 0 ? fi : steps_)) {
        frames.push_back({int(frames.size()), s, double(s) * sim_->dt()});
    }
    frames.push_back({int(frames.size()), steps_, double(steps_) * sim_->dt()});
    return frames;
}

bool Run::records_history(std::int64_t n) const {
    return n % config_.output.history_interval == 0 || n + 1 == steps_;
}

// Rank 0: run.json at the start of the loop (a restart keeps the original's start time).
void Run::start_manifest(const std::vector<RunFrame>& frames) {
    const bool keep = opt_.restart && fs::exists(opt_.results_dir / "run.json");
    manifest_ = keep ? read_run_manifest(opt_.results_dir) : RunManifest{};
    manifest_.model = config_.name;
    manifest_.nranks = comm_.size();
    manifest_.decomposition = dims_;
    manifest_.threads = omp_get_max_threads();
    manifest_.particles = global_particles_;
    manifest_.bonds = global_bonds_;
    manifest_.dt = sim_->dt();
    manifest_.dt_critical = sim_->time_step().critical;
    manifest_.steps = steps_;
    manifest_.fields = config_.output.fields;
    manifest_.frames = frames;
    manifest_.history_columns = sim_->history_columns();
    manifest_.status = RunStatus::Running;
    manifest_.finished.reset();
    manifest_.message.reset();
    int written = 0;
    for (const auto& f : frames)
        written += f.step < first_step_;
    manifest_.frames_written = written;
    if (!keep)
        manifest_.started = utc_now_seconds();
    write_run_manifest(opt_.results_dir, manifest_);
    // Already lists every frame: the last rewrite adds a status, a time and a message.
    std::error_code ec;
    const auto size = fs::file_size(opt_.results_dir / "run.json", ec);
    reserve_.allocate(opt_.results_dir / ".reserve", off_t(ec ? 0 : size) * 2 + (64 << 10));
}

// Rank 0: history.csv with a fresh header and, on a restart, the rows of the steps before the
// restart step kept (the file's first rows: they are in step order, one per step that
// records_history, so their number is known without reading their steps); progress.jsonl
// fresh, or appended to on a restart.
void Run::open_outputs() {
    const fs::path hist = opt_.results_dir / "history.csv";
    std::vector<std::string> kept;
    if (opt_.restart) {
        std::int64_t rows = 0;
        for (std::int64_t n = 0; n < first_step_; ++n)
            rows += records_history(n);
        std::ifstream in(hist);
        std::string line;
        std::getline(in, line); // header
        while (std::int64_t(kept.size()) < rows && std::getline(in, line))
            kept.push_back(line);
    }
    std::string head = "step,time";
    for (const auto& c : manifest_.history_columns)
        head += ',' + c;
    head += '\n';
    for (const auto& l : kept)
        head += l + '\n';
    history_.open(hist, false);
    history_.append(head);
    progress_.open(opt_.results_dir / "progress.jsonl", opt_.restart);
}

// Collective: rank 0 logs the run's size and time step, and which kernels the particles take
// (the speed a rank can reach depends on it).
void Run::log_start() {
    const std::int64_t in_vector =
        comm_.sum_of(std::int64_t(sim_->structured_particles(physics::sc::kRegular) +
                                  sim_->structured_particles(physics::sc::kMasked) +
                                  sim_->structured_particles(physics::sc::kRegularAlt) +
                                  sim_->structured_particles(physics::sc::kMaskedAlt) +
                                  sim_->structured_particles(physics::sc::kRegularRow) +
                                  sim_->structured_particles(physics::sc::kMaskedRow)));
    const std::int64_t in_structured = comm_.sum_of(std::int64_t(sim_->structured_particles()));
    if (comm_.rank() == 0) {
        spdlog::info("kernels: {} of {} particles in the {} vector kernels, {} more in the scalar "
                     "structured ones, the rest in the general loops",
                     in_vector, global_particles_, physics::structured_simd(),
                     in_structured - in_vector);
        spdlog::info("model {}: {} particles, {} bonds; {} ranks as {}x{}x{}, {} threads each, "
                     "{} vector kernels; "
                     "dt = {:.6g} s ({:.3f} of dt_crit = {:.6g} s, {}); {} steps from step {}",
                     config_.name, global_particles_, global_bonds_, comm_.size(), dims_[0],
                     dims_[1], dims_[2], omp_get_max_threads(), physics::structured_simd(),
                     sim_->dt(), sim_->dt() / sim_->time_step().critical,
                     sim_->time_step().critical, sim_->time_step().source, steps_, first_step_);
    }
}

// Collective: steps first_step_ .. steps_ with frames, history rows, progress lines and
// checkpoints on their schedules; stops at a signal (checkpoint written) or a diverged row.
// Returns kSolveCompleted (run.json not yet final), or the status of a run that ended
// otherwise (run.json written).
int Run::step_loop(const std::vector<RunFrame>& frames) {
    std::unordered_map<std::int64_t, int> frame_at;
    for (const auto& f : frames)
        frame_at[f.step] = f.frame;
    loop_start_ = std::chrono::steady_clock::now();
    sim_->reset_timers();
    const auto& out = config_.output;
    try {
        for (std::int64_t n = first_step_; n < steps_; ++n) {
            if ((n - first_step_) % kSignalCheckInterval == 0 && n > first_step_ &&
                comm_.any(g_stop != 0)) {
                checkpoint(n);
                if (comm_.rank() == 0) {
                    spdlog::warn("stopped by a signal: checkpoint at step {} written", n);
                }
                if (finish(RunStatus::Interrupted,
                           "stopped by a signal at step " + std::to_string(n))) {
                    return kSolveFailed;
                }
                return kSolveInterrupted;
            }
            if (auto it = frame_at.find(n); it != frame_at.end())
                write_frame(it->second);
            const bool record = records_history(n);
            const auto step_start = std::chrono::steady_clock::now();
            sim_->step(record);
            step_seconds_ +=
                std::chrono::duration<double>(std::chrono::steady_clock::now() - step_start)
                    .count();
            if (record) {
                const physics::HistoryRow row = sim_->history_row();
                append_history(row);
                if (first_break_row_ < 0 && row.values.size() > 3 && row.values[3] > 0) {
                    first_break_row_ = n;
                    elastic_seconds_ = step_seconds_;
                }
                // (the row's values are global exact sums: every rank stops at the same step)
                if (std::string why = sim_->divergence(row); !why.empty()) {
                    why += "; frames and history.csv hold the run up to that step. The model "
                           "is unstable: see docs/PHYSICS.md (\"Supported Poisson's ratios\"), "
                           "or give a smaller solver.dt or solver.dt_safety";
                    if (comm_.rank() == 0)
                        std::cerr << "dlsm-solve: error: " << why << std::endl;
                    (void)finish(RunStatus::Failed, why); // (a failure to write it: on stderr)
                    return kSolveDiverged;
                }
            }
            if ((n + 1) % out.progress_interval == 0 || n + 1 == steps_)
                progress(n + 1);
            if (out.checkpoint_interval > 0 && (n + 1) % out.checkpoint_interval == 0 &&
                n + 1 < steps_) {
                checkpoint(n + 1);
            }
        }
        write_frame(frame_at.at(steps_));
        // history.csv and progress.jsonl on the disk before run.json says "completed"
        if (auto o = collective(comm_, true,
                                [&] {
                                    history_.close();
                                    progress_.close();
                                });
            o.code) {
            throw_reported(o);
        }
    } catch (const Reported& e) { // (on stderr already)
        (void)finish(RunStatus::Failed, e.what());
        return kSolveFailed;
    } catch (const std::exception& e) {
        if (comm_.rank() == 0)
            std::cerr << "dlsm-solve: error: " << e.what() << std::endl;
        (void)finish(RunStatus::Failed, e.what());
        return kSolveFailed;
    }
    return kSolveCompleted;
}

// Collective: each region's largest time over the ranks (a rank that waits in the halo for a
// slower one shows it as halo time; the slowest rank's compute regions show why); rank 0 logs
// them with its own and the throughput.
void Run::log_completion() {
    const auto& t = sim_->timers();
    double most[8] = {t.halo,     t.strain,   t.bonds,     t.shear,
                      t.contacts, t.external, t.integrate, t.breaks};
    comm_.max(most, 8);
    if (comm_.rank() == 0) {
        const double wall =
            std::chrono::duration<double>(std::chrono::steady_clock::now() - loop_start_).count();
        // "step loop": the time inside Simulation::step only (no frames, history rows,
        // progress lines or checkpoints): the throughput figure bench/solver/run.sh reads.
        const double ps = double(global_particles_) * double(steps_ - first_step_);
        spdlog::info(
            "completed {} steps in {:.3f} s ({:.4g} particle-steps/s); step loop "
            "{:.3f} s ({:.4g} particle-steps/s); rank 0 regions "
            "(s): halo {:.3f}, strain {:.3f}, bonds {:.3f}, shear {:.3f}, contacts {:.3f}, "
            "external {:.3f}, integrate {:.3f}, breaks {:.3f}{}",
            steps_ - first_step_, wall, wall > 0 ? ps / wall : 0.0, step_seconds_,
            step_seconds_ > 0 ? ps / step_seconds_ : 0.0, t.halo, t.strain, t.bonds, t.shear,
            t.contacts, t.external, t.integrate, t.breaks,
            comm_.size() == 1
                ? std::string()
                : fmt::format("; largest over ranks (s): halo {:.3f}, strain {:.3f}, bonds "
                              "{:.3f}, shear {:.3f}, contacts {:.3f}, external {:.3f}, "
                              "integrate {:.3f}, breaks {:.3f}",
                              most[0], most[1], most[2], most[3], most[4], most[5], most[6],
                              most[7]));
        // the two phases of the step loop (bench/models/run.sh)
        const double gp = double(global_particles_);
        if (first_break_row_ < 0) {
            spdlog::info("phases: no broken bond in the history rows; elastic {} steps {:.3f} s",
                         steps_ - first_step_, step_seconds_);
        } else {
            const double es = double(first_break_row_ + 1 - first_step_);
            const double fs = double(steps_ - first_break_row_ - 1);
            const double ft = step_seconds_ - elastic_seconds_;
            spdlog::info("phases: first broken bond by step {} (history row); elastic {} steps "
                         "{:.3f} s ({:.4g} particle-steps/s); fracture {} steps {:.3f} s ({:.4g} "
                         "particle-steps/s)",
                         first_break_row_, es, elastic_seconds_,
                         elastic_seconds_ > 0 ? gp * es / elastic_seconds_ : 0.0, fs, ft,
                         ft > 0 ? gp * fs / ft : 0.0);
        }
    }
}

// Collective: set-up, restore (--restart), the step loop, the final run.json.
int Run::execute() {
    if (int code = setup())
        return code;
    if (opt_.restart) {
        try {
            restore();
        } catch (const Error& e) {
            return exit_code_of(e) == kSolveBadInput ? kSolveBadInput : kSolveFailed;
        }
    }
    const std::vector<RunFrame> frames = plan_frames();
    if (auto o = collective(comm_, true,
                            [&] {
                                start_manifest(frames);
                                open_outputs();
                            });
        o.code) {
        return o.code;
    }
    log_start();
    if (const int code = step_loop(frames); code != kSolveCompleted)
        return code;
    if (finish(RunStatus::Completed))
        return kSolveFailed;
    log_completion();
    return kSolveCompleted;
}

} // namespace

void request_stop() {
    g_stop = 1;
}

int exit_status(const Error& error) {
    return exit_code_of(error);
}

std::array<int, 3> parse_decomposition(const std::string& text) {
    std::array<int, 3> d{};
    char x1 = 0, x2 = 0;
    std::istringstream in(text);
    if (!(in >> d[0] >> x1 >> d[1] >> x2 >> d[2]) || x1 != 'x' || x2 != 'x' || !in.eof() ||
        d[0] < 1 || d[1] < 1 || d[2] < 1) {
        throw Error(ErrorCode::InvalidConfig,
                    "--decomp \"" + text +
                        "\" is not a process grid like 2x2x1 (three positive "
                        "integers joined by x)");
    }
    return d;
}

int solve(const SolveOptions& options, Comm& comm) {
    if (options.threads > 0)
        omp_set_num_threads(options.threads);
    Run run(options, comm);
    const int code = run.execute();
    // Every rank leaves together, after rank 0 has written run.json: mpirun terminates the
    // remaining ranks within a second of the first non-zero exit.
    (void)comm.sum_of(std::int64_t(0));
    return code;
}

int cut(const fs::path& model_dir, int nranks,
        const std::optional<std::array<int, 3>>& decomposition, bool force, Comm& comm) {
    const auto o = collective(comm, true, [&] {
        const Model model = load_model(model_dir);
        const std::array<int, 3> d =
            decomposition
                ? *decomposition
                : physics::choose_grid(nranks, bounds_of(model.data.particles), model.config.domain,
                                       1.5 * model.config.lattice.spacing);
        if (d[0] * d[1] * d[2] != nranks) {
            throw Error(ErrorCode::InvalidConfig, "--decomp does not have --ranks subdomains");
        }
        const std::string fp = model_fingerprint(model_dir);
        const fs::path dir = model_dir / partition_dir_name(d);
        bool exists = false;
        const bool same = partition_matches(dir, d, fp, exists);
        if (exists && !force) {
            throw Error(
                ErrorCode::InvalidConfig,
                dir.string() + " already exists" +
                    (same ? " (cut from this model)" : " (cut from another version of the model)") +
                    "; use --force to replace it");
        }
        write_partition(model_dir, model, d, fp);
        std::cout << "dlsm-solve: wrote " << dir.string() << " (" << nranks << " ranks as " << d[0]
                  << "x" << d[1] << "x" << d[2] << ")" << std::endl;
    });
    return o.code;
}

} // namespace dlsm::driver
