// The Collector (collector.hpp): merges a results folder into merged/results.h5 (format
// "dlsm-merged", version 1), merged/results.xdmf, merged/history.csv and merged/plots/*.gp.
// Layouts: docs/FORMATS.md ("Merged results").
//
// Order of work, so that a failure leaves the output folder as it was:
//   1. read and check run.json and every rank's geometry file (nothing written yet);
//   2. write every output under "<final name>.tmp" in out_dir, merging and checking the frame
//      files one frame at a time (all ranks of that frame in memory, never all frames);
//   3. rename the temporary files into place (results.h5 first);
//   4. run gnuplot on each script (posix_spawn, no shell); failures are reported, not thrown.
// On an exception in 1-2 the temporary files (and folders this merge created) are removed.
#include "dlsm/collector/collector.hpp"

#include <sys/wait.h>

#include <algorithm>
#include <array>
#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <map>
#include <optional>
#include <set>
#include <sstream>
#include <string_view>
#include <system_error>
#include <utility>

#include "dlsm/base/atomic_file.hpp"
#include "dlsm/base/error.hpp"
#include "dlsm/base/paths.hpp"
#include "dlsm/base/process.hpp"
#include "dlsm/h5/h5_util.hpp"

namespace dlsm {

namespace fs = std::filesystem;

namespace {

constexpr const char* kMergedFormat = "dlsm-merged";
constexpr const char* kH5Name = "results.h5";
constexpr const char* kXdmfName = "results.xdmf";
constexpr const char* kHistoryName = "history.csv";
constexpr const char* kPlotsFolder = "plots";
// Longest a gnuplot run may take before it is killed.
constexpr std::chrono::seconds kGnuplotTimeout{120};
// Bytes of a failing gnuplot's stderr kept for the report.
constexpr std::size_t kStderrKeep = 2048;

[[noreturn]] void fail_result(const fs::path& file, const std::string& message) {
    throw Error(ErrorCode::InvalidResult, file.string() + ": " + message);
}

// "000012": the merged frame group name (at least 6 digits, like the frame file names).
std::string frame_group_name(int frame) {
    char buffer[32];
    std::snprintf(buffer, sizeof buffer, "%06d", frame);
    return buffer;
}

// Shortest text that reads back to the same double (up to 17 significant digits).
std::string exact_number(double value) {
    char buffer[64];
    for (int digits = 1; digits <= 17; ++digits) {
        std::snprintf(buffer, sizeof buffer, "%.*g", digits, value);
        if (std::strtod(buffer, nullptr) == value)
            break;
    }
    return buffer;
}

std::string xml_escape(const std::string& text) {
    std::string out;
    for (const char c : text) {
        switch (c) {
        case '&':
            out += "&amp;";
            break;
        case '<':
            out += "&lt;";
            break;
        case '>':
            out += "&gt;";
            break;
        case '"':
            out += "&quot;";
            break;
        case '\'':
            out += "&apos;";
            break;
        default:
            // Control characters but tab become '?' (XML 1.0 forbids most of them).
            out += (static_cast<unsigned char>(c) < 0x20 && c != '\t') ? '?' : c;
        }
    }
    return out;
}

// A name usable in a file name and inside a gnuplot single-quoted string: characters outside
// [A-Za-z0-9_.+-] become '_' (so no quote, backquote, space, '/' or control character).
std::string safe_name(const std::string& name) {
    std::string out;
    for (const char c : name) {
        const bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') ||
                        (c >= '0' && c <= '9') || c == '_' || c == '.' || c == '+' || c == '-';
        out += ok ? c : '_';
    }
    return out.empty() ? std::string("_") : out;
}

// ---------------------------------------------------------------------------------------------
// Staging: temporary outputs, committed together at the end or removed on failure.

class Staging {
public:
    Staging() = default;
    Staging(const Staging&) = delete;
    Staging& operator=(const Staging&) = delete;
    ~Staging() { abandon(); }

    // Creates `dir` (and missing parents), remembering which folders this merge created.
    void create_folder(const fs::path& dir) {
        std::vector<fs::path> missing;
        for (fs::path p = dir; !p.empty(); p = p.parent_path()) {
            std::error_code ec;
            if (fs::exists(p, ec) || p == p.parent_path())
                break;
            missing.push_back(p);
        }
        std::error_code ec;
        fs::create_directories(dir, ec);
        if (ec) {
            throw Error(ErrorCode::Io,
                        dir.string() + ": cannot create the folder: " + ec.message());
        }
        created_folders_.insert(created_folders_.end(), missing.begin(), missing.end());
    }
    // Registers the temporary file of `final_path` ("<final_path>.tmp") and returns it.
    fs::path add(const fs::path& final_path) {
        entries_.emplace_back(temp_path_of(final_path), final_path);
        return entries_.back().first;
    }
    // Renames every temporary file into place, in the order they were added.
    void commit() {
        for (auto& [tmp, final_path] : entries_) {
            commit_temp_file(tmp, final_path);
            tmp.clear();
        }
        entries_.clear();
        created_folders_.clear();
    }
    // Removes the temporary files not committed, then the folders created (if empty).
    void abandon() noexcept {
        for (const auto& entry : entries_) {
            std::error_code ec;
            if (!entry.first.empty())
                fs::remove(entry.first, ec);
        }
        entries_.clear();
        for (const fs::path& dir : created_folders_) { // deepest first
            std::error_code ec;
            fs::remove(dir, ec); // only removes an empty folder
        }
        created_folders_.clear();
    }

private:
    std::vector<std::pair<fs::path, fs::path>> entries_; // (tmp, final)
    std::vector<fs::path> created_folders_;              // deepest first
};

void write_text_file(const fs::path& path, const std::string& contents) {
    std::ofstream out(path, std::ios::binary | std::ios::trunc);
    out.write(contents.data(), static_cast<std::streamsize>(contents.size()));
    out.close();
    if (!out)
        throw Error(ErrorCode::Io, path.string() + ": cannot write: " + std::strerror(errno));
}

// ---------------------------------------------------------------------------------------------
// Geometry: the merged particle order and each rank's permutation into it.

struct MergedGeometry {
    std::vector<std::int64_t> id;       // [N] ascending
    std::vector<Vec3> position;         // [N]
    std::vector<std::int32_t> material; // [N]
    std::vector<double> volume;         // [N]
    // Per rank: its ids (the order of its frames) and the merged row of each.
    std::vector<std::vector<std::int64_t>> rank_id;
    std::vector<std::vector<std::size_t>> rank_row;
};

MergedGeometry read_geometry(const fs::path& results_dir, const RunManifest& run) {
    MergedGeometry m;
    std::vector<GeometryData> ranks(static_cast<std::size_t>(run.nranks));
    std::size_t total = 0;
    for (int r = 0; r < run.nranks; ++r) {
        const fs::path path = results_dir / geometry_file_name(r);
        std::error_code ec;
        if (!fs::is_regular_file(path, ec)) {
            fail_result(path, "missing: rank " + std::to_string(r) + " of " +
                                  std::to_string(run.nranks) +
                                  " has not written its geometry file (run.json: nranks = " +
                                  std::to_string(run.nranks) + ")");
        }
        GeometryData g = read_geometry_h5(path);
        if (g.rank != r)
            fail_result(path, "attribute \"rank\" = " + std::to_string(g.rank) +
                                  " differs from the rank of its name (" + std::to_string(r) + ")");
        if (g.nranks != run.nranks)
            fail_result(path,
                        "attribute \"nranks\" = " + std::to_string(g.nranks) +
                            " differs from run.json's nranks = " + std::to_string(run.nranks));
        total += g.size();
        ranks[static_cast<std::size_t>(r)] = std::move(g);
    }
    if (static_cast<std::int64_t>(total) != run.particles) {
        fail_result(results_dir / "run.json", "particles = " + std::to_string(run.particles) +
                                                  " but the " + std::to_string(run.nranks) +
                                                  " geometry files hold " + std::to_string(total) +
                                                  " particles");
    }
    // Merged order: k-way merge of the ranks' ascending id lists (a min-heap of rank heads).
    using Head = std::pair<std::int64_t, std::size_t>; // (id, rank)
    std::vector<Head> heap;
    std::vector<std::size_t> next(ranks.size(), 0);
    auto later = [](const Head& a, const Head& b) { return a > b; };
    for (std::size_t r = 0; r < ranks.size(); ++r) {
        if (!ranks[r].id.empty())
            heap.emplace_back(ranks[r].id[0], r);
    }
    std::make_heap(heap.begin(), heap.end(), later);
    m.id.reserve(total);
    m.position.reserve(total);
    m.material.reserve(total);
    m.volume.reserve(total);
    m.rank_row.resize(ranks.size());
    for (std::size_t r = 0; r < ranks.size(); ++r)
        m.rank_row[r].resize(ranks[r].size());
    std::optional<std::size_t> last_rank;
    while (!heap.empty()) {
        std::pop_heap(heap.begin(), heap.end(), later);
        const auto [id, r] = heap.back();
        heap.pop_back();
        if (!m.id.empty() && m.id.back() == id) {
            fail_result(
                results_dir / geometry_file_name(static_cast<int>(r)),
                "particle id " + std::to_string(id) + " is also owned by rank " +
                    std::to_string(*last_rank) + " (" +
                    (results_dir / geometry_file_name(static_cast<int>(*last_rank))).string() +
                    "): ids must be unique across ranks");
        }
        const std::size_t k = next[r]++;
        m.rank_row[r][k] = m.id.size();
        m.id.push_back(id);
        m.position.push_back(ranks[r].position[k]);
        m.material.push_back(ranks[r].material[k]);
        m.volume.push_back(ranks[r].volume[k]);
        last_rank = r;
        if (next[r] < ranks[r].size()) {
            heap.emplace_back(ranks[r].id[next[r]], r);
            std::push_heap(heap.begin(), heap.end(), later);
        }
    }
    m.rank_id.resize(ranks.size());
    for (std::size_t r = 0; r < ranks.size(); ++r)
        m.rank_id[r] = std::move(ranks[r].id);
    return m;
}

// ---------------------------------------------------------------------------------------------
// The merged HDF5 file

// One frame of all ranks in merged order; the arrays are reused from frame to frame.
struct MergedFrame {
    std::vector<Vec3> displacement;
    std::vector<Vec3> velocity;
    std::vector<Sym6> strain; // XDMF Tensor6 order xx, xy, xz, yy, yz, zz
    std::vector<float> damage;
    std::vector<std::int32_t> broken_bonds;
};

void write_attribute_array(const h5::Group& group, const std::string& name, hid_t file_type,
                           hid_t memory_type, const void* data, std::size_t count) {
    h5::init();
    const hsize_t dims[1] = {static_cast<hsize_t>(count)};
    h5::DataspaceHandle space(H5Screate_simple(1, dims, nullptr));
    if (!space.valid())
        group.fail_io("cannot create attribute \"" + name + "\" of " + group.path());
    h5::AttributeHandle attr(
        H5Acreate2(group.id(), name.c_str(), file_type, space.get(), H5P_DEFAULT, H5P_DEFAULT));
    if (!attr.valid() || (count > 0 && H5Awrite(attr.get(), memory_type, data) < 0))
        group.fail_io("cannot write attribute \"" + name + "\" of " + group.path());
}

// Reads frame `entry` of every rank, checks it against run.json and the geometry, and puts
// its rows into merged order in `out`.
void gather_frame(const fs::path& results_dir, const RunManifest& run, const RunFrame& entry,
                  const MergedGeometry& geometry, MergedFrame& out) {
    for (int r = 0; r < run.nranks; ++r) {
        const auto ur = static_cast<std::size_t>(r);
        const fs::path path = results_dir / frame_file_name(entry.frame, r);
        const FrameData f = read_frame_h5(path);
        auto mismatch = [&](const std::string& what, const std::string& found,
                            const std::string& expected, const std::string& source) {
            fail_result(path, "attribute \"" + what + "\" = " + found + " differs from " + source +
                                  " (" + expected + ")");
        };
        if (f.frame != entry.frame)
            mismatch("frame", std::to_string(f.frame), std::to_string(entry.frame),
                     "the frame of its file name");
        if (f.rank != r)
            mismatch("rank", std::to_string(f.rank), std::to_string(r),
                     "the rank of its file name");
        if (f.nranks != run.nranks)
            mismatch("nranks", std::to_string(f.nranks), std::to_string(run.nranks),
                     "run.json's nranks");
        if (f.step != entry.step)
            mismatch("step", std::to_string(f.step), std::to_string(entry.step),
                     "run.json's step of frame " + std::to_string(entry.frame));
        if (f.time != entry.time)
            mismatch("time", exact_number(f.time), exact_number(entry.time),
                     "run.json's time of frame " + std::to_string(entry.frame));

        const std::vector<std::int64_t>& ids = geometry.rank_id[ur];
        const fs::path geometry_path = results_dir / geometry_file_name(r);
        if (f.id.size() != ids.size()) {
            fail_result(path, "holds " + std::to_string(f.id.size()) + " particles, the rank's " +
                                  "geometry file " + geometry_path.string() + " holds " +
                                  std::to_string(ids.size()));
        }
        const auto [a, b] = std::mismatch(f.id.begin(), f.id.end(), ids.begin());
        if (a != f.id.end()) {
            const auto k = static_cast<std::size_t>(a - f.id.begin());
            fail_result(path, "dataset /id[" + std::to_string(k) + "] = " + std::to_string(*a) +
                                  " differs from the rank's geometry file " +
                                  geometry_path.string() + " (/id[" + std::to_string(k) +
                                  "] = " + std::to_string(*b) + ")");
        }
        if (f.size() == 0)
            continue; // a rank without particles writes only /id
        auto require = [&](bool present, Field field) {
            if (run.has_field(field) && !present) {
                fail_result(path, std::string("missing dataset /") + to_string(field) +
                                      " (run.json lists the field \"" + to_string(field) + "\")");
            }
            return run.has_field(field);
        };
        const std::vector<std::size_t>& row = geometry.rank_row[ur];
        if (require(!f.displacement.empty(), Field::Displacement)) {
            for (std::size_t k = 0; k < f.size(); ++k)
                out.displacement[row[k]] = f.displacement[k];
        }
        if (require(!f.velocity.empty(), Field::Velocity)) {
            for (std::size_t k = 0; k < f.size(); ++k)
                out.velocity[row[k]] = f.velocity[k];
        }
        if (require(!f.strain.empty(), Field::Strain)) {
            for (std::size_t k = 0; k < f.size(); ++k) {
                Sym6& s = out.strain[row[k]];
                for (std::size_t c = 0; c < 6; ++c)
                    s[c] = f.strain[k][static_cast<std::size_t>(kTensor6FromVoigt[c])];
            }
        }
        if (require(!f.damage.empty(), Field::Damage)) {
            for (std::size_t k = 0; k < f.size(); ++k) {
                out.damage[row[k]] = f.damage[k];
                out.broken_bonds[row[k]] = f.broken_bonds[k];
            }
        }
    }
}

// Writes the merged HDF5 file to `tmp` (not renamed here). Error messages name `final_path`
// for the output and each input file for input errors.
void write_merged_h5(const fs::path& tmp, const fs::path& final_path, const fs::path& results_dir,
                     const RunManifest& run, MergedGeometry& geometry,
                     const std::vector<RunFrame>& frames, const MergeOptions& options) {
    h5::init();
    h5::PropListHandle fcpl(H5Pcreate(H5P_FILE_CREATE));
    h5::PropListHandle fapl(H5Pcreate(H5P_FILE_ACCESS));
    if (fapl.valid()) {
        H5Pset_file_locking(fapl.get(), 1, 1);
        H5Pset_fclose_degree(fapl.get(), H5F_CLOSE_SEMI);
    }
    h5::FileHandle handle(H5Fcreate(tmp.c_str(), H5F_ACC_TRUNC,
                                    fcpl.valid() ? fcpl.get() : H5P_DEFAULT,
                                    fapl.valid() ? fapl.get() : H5P_DEFAULT));
    if (!handle.valid()) {
        throw Error(ErrorCode::Io, final_path.string() + ": cannot create " + tmp.string() + ": " +
                                       h5::last_error());
    }
    h5::File file(std::move(handle), final_path.string(), ErrorCode::InvalidResult);
    const std::size_t n = geometry.id.size();
    {
        const h5::Group root = file.root();
        h5::write_attribute_string(root, "format", kMergedFormat);
        h5::write_attribute_i32(root, "version", kMergedFormatVersion);
        h5::write_attribute_string(root, "model", run.model);
        h5::write_attribute_i32(root, "nranks", run.nranks);
        h5::write_attribute_i64(root, "particles", static_cast<std::int64_t>(n));
        {
            const h5::Group particles = h5::create_group(root, "particles");
            h5::write_column(particles, "id", geometry.id);
            h5::write_rows(particles, "position", geometry.position);
            h5::write_column(particles, "material", geometry.material);
            h5::write_column(particles, "volume", geometry.volume);
            std::vector<std::int64_t> vertex(n);
            for (std::size_t k = 0; k < n; ++k)
                vertex[k] = static_cast<std::int64_t>(k);
            h5::write_column(particles, "vertex", vertex);
        }
        // Not needed any more: keep memory at a few arrays of N (swapped out: `= {}` would
        // keep the capacity).
        decltype(geometry.position)().swap(geometry.position);
        decltype(geometry.material)().swap(geometry.material);
        decltype(geometry.volume)().swap(geometry.volume);

        const h5::Group frames_group = h5::create_group(root, "frames");
        MergedFrame merged;
        if (run.has_field(Field::Displacement))
            merged.displacement.assign(n, Vec3{});
        if (run.has_field(Field::Velocity))
            merged.velocity.assign(n, Vec3{});
        if (run.has_field(Field::Strain))
            merged.strain.assign(n, Sym6{});
        if (run.has_field(Field::Damage)) {
            merged.damage.assign(n, 0.0f);
            merged.broken_bonds.assign(n, 0);
        }
        std::vector<std::int32_t> indices;
        std::vector<std::int64_t> steps;
        std::vector<double> times;
        if (options.progress)
            options.progress(0, frames.size());
        for (const RunFrame& entry : frames) {
            gather_frame(results_dir, run, entry, geometry, merged);
            const h5::Group g = h5::create_group(frames_group, frame_group_name(entry.frame));
            h5::write_attribute_i32(g, "frame", entry.frame);
            h5::write_attribute_i64(g, "step", entry.step);
            h5::write_attribute_f64(g, "time", entry.time);
            if (run.has_field(Field::Displacement))
                h5::write_rows(g, "displacement", merged.displacement);
            if (run.has_field(Field::Velocity))
                h5::write_rows(g, "velocity", merged.velocity);
            if (run.has_field(Field::Strain))
                h5::write_rows(g, "strain", merged.strain);
            if (run.has_field(Field::Damage)) {
                h5::write_column(g, "damage", merged.damage);
                h5::write_column(g, "broken_bonds", merged.broken_bonds);
            }
            indices.push_back(entry.frame);
            steps.push_back(entry.step);
            times.push_back(entry.time);
            if (options.progress)
                options.progress(indices.size(), frames.size());
        }
        write_attribute_array(frames_group, "frames", H5T_STD_I32LE, H5T_NATIVE_INT32,
                              indices.data(), indices.size());
        write_attribute_array(frames_group, "steps", H5T_STD_I64LE, H5T_NATIVE_INT64, steps.data(),
                              steps.size());
        write_attribute_array(frames_group, "times", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE,
                              times.data(), times.size());
    }
    file.close();
}

// ---------------------------------------------------------------------------------------------
// XDMF

std::string xdmf_data_item(const std::string& dataset, const char* number_type, int precision,
                           std::size_t n, int cols) {
    std::string dims = std::to_string(n);
    if (cols > 0)
        dims += " " + std::to_string(cols);
    return std::string("<DataItem Format=\"HDF\" NumberType=\"") + number_type + "\" Precision=\"" +
           std::to_string(precision) + "\" Dimensions=\"" + dims + "\">" + kH5Name + ":" + dataset +
           "</DataItem>";
}

std::string xdmf_attribute(const std::string& name, const char* type, const std::string& item) {
    return "        <Attribute Name=\"" + name + "\" AttributeType=\"" + type +
           "\" Center=\"Node\">\n          " + item + "\n        </Attribute>\n";
}

std::string make_xdmf(const RunManifest& run, std::size_t n, const std::vector<RunFrame>& frames) {
    std::ostringstream x;
    x << "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n"
      << "<!-- dlsm merged results (docs/FORMATS.md, Merged results); strain is Tensor6 in the "
         "order"
      << " xx, xy, xz, yy, yz, zz. -->\n"
      << "<Xdmf Version=\"3.0\">\n"
      << "  <Domain>\n"
      << "    <Grid Name=\"" << xml_escape(run.model.empty() ? "dlsm" : run.model)
      << "\" GridType=\"Collection\" CollectionType=\"Temporal\">\n";
    for (const RunFrame& f : frames) {
        const std::string group = "/frames/" + frame_group_name(f.frame) + "/";
        x << "      <Grid Name=\"frame_" << frame_group_name(f.frame)
          << "\" GridType=\"Uniform\">\n"
          << "        <Time Value=\"" << exact_number(f.time) << "\"/>\n"
          << "        <Topology TopologyType=\"Polyvertex\" NumberOfElements=\"" << n
          << "\" NodesPerElement=\"1\">\n"
          << "          " << xdmf_data_item("/particles/vertex", "Int", 8, n, 0) << "\n"
          << "        </Topology>\n"
          << "        <Geometry GeometryType=\"XYZ\">\n"
          << "          " << xdmf_data_item("/particles/position", "Float", 8, n, 3) << "\n"
          << "        </Geometry>\n";
        if (run.has_field(Field::Displacement)) {
            x << xdmf_attribute("displacement", "Vector",
                                xdmf_data_item(group + "displacement", "Float", 8, n, 3));
        }
        if (run.has_field(Field::Velocity)) {
            x << xdmf_attribute("velocity", "Vector",
                                xdmf_data_item(group + "velocity", "Float", 8, n, 3));
        }
        if (run.has_field(Field::Strain)) {
            x << xdmf_attribute("strain", "Tensor6",
                                xdmf_data_item(group + "strain", "Float", 8, n, 6));
        }
        if (run.has_field(Field::Damage)) {
            x << xdmf_attribute("damage", "Scalar",
                                xdmf_data_item(group + "damage", "Float", 4, n, 0));
            x << xdmf_attribute("broken_bonds", "Scalar",
                                xdmf_data_item(group + "broken_bonds", "Int", 4, n, 0));
        }
        x << xdmf_attribute("material", "Scalar",
                            xdmf_data_item("/particles/material", "Int", 4, n, 0));
        x << xdmf_attribute("id", "Scalar", xdmf_data_item("/particles/id", "Int", 8, n, 0));
        x << "      </Grid>\n";
    }
    x << "    </Grid>\n  </Domain>\n</Xdmf>\n";
    return x.str();
}

// ---------------------------------------------------------------------------------------------
// history.csv and the gnuplot scripts

std::vector<std::string> split_csv_header(std::string line) {
    if (!line.empty() && line.back() == '\r')
        line.pop_back();
    std::vector<std::string> out;
    std::size_t start = 0;
    while (true) {
        const std::size_t comma = line.find(',', start);
        out.push_back(line.substr(start, comma == std::string::npos ? comma : comma - start));
        if (comma == std::string::npos)
            break;
        start = comma + 1;
    }
    return out;
}

// Copies the complete lines of `source` (up to its last newline: the solver may be appending a
// row) to `tmp`. Returns the header line's columns (empty when not even the header is
// complete).
std::vector<std::string> copy_history(const fs::path& source, const fs::path& tmp) {
    std::ifstream in(source, std::ios::binary);
    if (!in)
        throw Error(ErrorCode::Io, source.string() + ": cannot open: " + std::strerror(errno));
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out)
        throw Error(ErrorCode::Io, tmp.string() + ": cannot create: " + std::strerror(errno));
    std::vector<char> buffer(std::size_t{1} << 20);
    std::uintmax_t copied = 0;
    std::uintmax_t complete = 0; // bytes up to and including the last newline
    std::string header;
    bool header_done = false;
    while (in) {
        in.read(buffer.data(), static_cast<std::streamsize>(buffer.size()));
        const auto got = static_cast<std::size_t>(in.gcount());
        if (got == 0)
            break;
        for (std::size_t k = got; k-- > 0;) {
            if (buffer[k] == '\n') {
                complete = copied + k + 1;
                break;
            }
        }
        if (!header_done) {
            const auto end =
                std::find(buffer.begin(), buffer.begin() + static_cast<long>(got), '\n');
            header.append(buffer.begin(), end);
            header_done = end != buffer.begin() + static_cast<long>(got);
        }
        out.write(buffer.data(), static_cast<std::streamsize>(got));
        copied += got;
    }
    if (in.bad())
        throw Error(ErrorCode::Io, source.string() + ": cannot read: " + std::strerror(errno));
    out.close();
    if (!out)
        throw Error(ErrorCode::Io, tmp.string() + ": cannot write: " + std::strerror(errno));
    if (complete != copied) {
        std::error_code ec;
        fs::resize_file(tmp, complete, ec);
        if (ec)
            throw Error(ErrorCode::Io, tmp.string() + ": cannot truncate: " + ec.message());
    }
    return header_done ? split_csv_header(header) : std::vector<std::string>{};
}

struct PlotScript {
    std::string name;     // file stem: <name>.gp writes <name>.png
    std::string contents; // gnuplot commands
};

// `columns` are history.csv's columns (step, time, ...). Column k is gnuplot's column k+1.
std::vector<PlotScript> make_plot_scripts(const std::vector<std::string>& columns) {
    std::map<std::string, std::size_t> column_of;
    for (std::size_t k = 0; k < columns.size(); ++k)
        column_of.emplace(columns[k], k + 1);
    auto has = [&](const std::string& c) { return column_of.count(c) > 0; };

    std::vector<PlotScript> scripts;
    std::set<std::string> used;
    // curves: (x column, y column, title)
    auto add = [&](const std::string& stem, const std::string& description,
                   const std::string& xlabel, const std::string& ylabel,
                   const std::vector<std::pair<std::string, std::string>>& curves) {
        std::string name = safe_name(stem);
        for (int k = 2; used.count(name) > 0; ++k)
            name = safe_name(stem) + "_" + std::to_string(k);
        used.insert(name);
        std::ostringstream s;
        s << "# " << name << ": " << description << ", from ../history.csv.\n"
          << "# Written by the dlsm Collector; run in this folder: gnuplot " << name << ".gp\n"
          << "if (strstrt(GPVAL_TERMINALS, 'pngcairo') > 0) {\n"
          << "    set terminal pngcairo size 1024,720 noenhanced\n"
          << "} else {\n"
          << "    set terminal png size 1024,720 noenhanced\n"
          << "}\n"
          << "set output '" << name << ".png'\n"
          << "set datafile separator ','\n"
          << "set title '" << name << "' noenhanced\n"
          << "set xlabel '" << xlabel << "'\n"
          << "set ylabel '" << ylabel << "'\n"
          << "set grid\n"
          << "set key noenhanced\n"
          << "plot ";
        for (std::size_t k = 0; k < curves.size(); ++k) {
            if (k > 0)
                s << ", \\\n     ";
            s << "'../" << kHistoryName << "' skip 1 using " << column_of.at(curves[k].first) << ":"
              << column_of.at(curves[k].second) << " with lines title '"
              << safe_name(curves[k].second) << "'";
        }
        s << "\n";
        scripts.push_back({name, s.str()});
    };

    if (has("time")) {
        std::vector<std::pair<std::string, std::string>> energy;
        for (const char* c : {"kinetic_energy", "strain_energy", "total_energy"}) {
            if (has(c))
                energy.emplace_back("time", c);
        }
        if (!energy.empty())
            add("energy", "kinetic, strain and total energy (J) against time (s)", "time (s)",
                "energy (J)", energy);
        if (has("broken_bonds"))
            add("broken_bonds", "broken bonds against time (s)", "time (s)", "broken bonds",
                {{"time", "broken_bonds"}});
    }
    auto ends_with = [](const std::string& s, std::string_view suffix) {
        return s.size() > suffix.size() &&
               std::string_view(s).substr(s.size() - suffix.size()) == suffix;
    };
    for (const std::string& c : columns) { // in column order: the model's order
        if (ends_with(c, "_stress")) {
            const std::string boundary = c.substr(0, c.size() - 7);
            if (has(boundary + "_strain")) {
                add("stress_strain_" + boundary,
                    "stress (Pa) against strain of boundary " + safe_name(boundary), "strain (1)",
                    "stress (Pa)", {{boundary + "_strain", c}});
            }
        }
    }
    if (has("time")) {
        for (const std::string& c : columns) {
            if (ends_with(c, "_vx")) {
                const std::string probe = c.substr(0, c.size() - 3);
                if (has(probe + "_vy") && has(probe + "_vz")) {
                    add("probe_" + probe,
                        "velocity components (m/s) of probe " + safe_name(probe) +
                            " against time (s)",
                        "time (s)", "velocity (m/s)",
                        {{"time", c}, {"time", probe + "_vy"}, {"time", probe + "_vz"}});
                }
            }
        }
    }
    return scripts;
}

// ---------------------------------------------------------------------------------------------
// Running gnuplot: an argument vector, no shell (dlsm/base/process.hpp).

// The executable file `program` names: itself when it contains a '/', else the first match in
// PATH (absolute). nullopt when there is none.
std::optional<fs::path> find_program(const std::string& program) {
    if (program.empty())
        return std::nullopt;
    const std::optional<fs::path> found = find_in_path(program);
    if (!found || !is_executable_file(*found))
        return std::nullopt;
    return fs::absolute(*found);
}

struct RunResult {
    bool ok = false;
    std::string message; // why not ok (exit status, signal, stderr excerpt)
};

// Runs `program` with `args` (argv[1..]) in folder `cwd`, stdin and stdout on /dev/null,
// stderr captured; kills it after `timeout`.
RunResult run_program(const fs::path& program, const std::vector<std::string>& args,
                      const fs::path& cwd, std::chrono::seconds timeout) {
    SpawnOptions o;
    o.argv.push_back(program.string());
    o.argv.insert(o.argv.end(), args.begin(), args.end());
    o.search_path = false;
    o.work_dir = cwd;
    o.err = Stdio::pipe();
    o.signals = SignalReset::None;
    Captured c;
    try {
        c = run_captured(o, {kStderrKeep, timeout});
    } catch (const Error& e) {
        return {false, e.what()}; // "cannot start PROGRAM: reason" (also a missing cwd)
    }
    const int status = c.wait_status;
    const std::string detail = c.output.empty() ? "" : ": " + c.output;
    if (c.timed_out)
        return {false, "killed after " + std::to_string(timeout.count()) + " s" + detail};
    if (status < 0)
        return {false, "failed" + detail};
    if (WIFEXITED(status) && WEXITSTATUS(status) == 0)
        return {true, ""};
    if (WIFEXITED(status))
        return {false, "exit status " + std::to_string(WEXITSTATUS(status)) + detail};
    if (WIFSIGNALED(status))
        return {false, "killed by signal " + std::to_string(WTERMSIG(status)) + detail};
    return {false, "failed" + detail};
}

bool is_png(const fs::path& path) {
    static constexpr unsigned char kSignature[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
    std::ifstream in(path, std::ios::binary);
    unsigned char head[8] = {};
    in.read(reinterpret_cast<char*>(head), sizeof head);
    return in.gcount() == 8 && std::memcmp(head, kSignature, 8) == 0;
}

void make_plots(const MergeOptions& options, const fs::path& plots_dir, bool have_history,
                MergeReport& report) {
    if (!options.plots) {
        report.plots_message = "plots not requested (MergeOptions::plots = false)";
        return;
    }
    if (!have_history) {
        report.plots_message = "no history.csv in the results folder yet: nothing to plot";
        return;
    }
    if (report.plot_scripts.empty()) {
        report.plots_message = "history.csv has no column to plot";
        return;
    }
    const std::optional<fs::path> gnuplot = find_program(options.gnuplot);
    if (!gnuplot) {
        report.plots_message = "gnuplot program \"" + options.gnuplot +
                               "\" not found (install gnuplot, e.g. Debian's gnuplot-nox): "
                               "the scripts in " +
                               plots_dir.string() + " were not run";
        return;
    }
    std::vector<std::string> failures;
    for (const fs::path& script : report.plot_scripts) {
        fs::path png = script;
        png.replace_extension(".png");
        std::error_code ec;
        fs::remove(png, ec); // a stale image of the previous merge must not pass for a new one
        const RunResult r =
            run_program(*gnuplot, {script.filename().string()}, plots_dir, kGnuplotTimeout);
        if (!r.ok) {
            failures.push_back(script.filename().string() + ": " + r.message);
        } else if (!is_png(png)) {
            failures.push_back(script.filename().string() + ": gnuplot did not write the PNG " +
                               png.filename().string());
        } else {
            report.plot_images.push_back(png);
        }
    }
    report.plots_made = failures.empty();
    if (!failures.empty()) {
        report.plots_message = "gnuplot (" + gnuplot->string() + ") failed on " +
                               std::to_string(failures.size()) + " of " +
                               std::to_string(report.plot_scripts.size()) + " scripts:";
        for (const std::string& f : failures)
            report.plots_message += "\n  " + f;
    }
}

} // namespace

MergeReport merge_results(const fs::path& results_dir, const MergeOptions& options) {
    // 1. Inputs that every output depends on; nothing is written before they are checked.
    const RunManifest run = read_run_manifest(results_dir);
    MergedGeometry geometry = read_geometry(results_dir, run);

    MergeReport report;
    report.run_status = run.status;
    report.run_message = run.message.value_or("");
    report.particles = static_cast<std::int64_t>(geometry.id.size());
    std::vector<RunFrame> complete;
    for (const RunFrame& entry : run.frames) {
        MissingFrame missing{entry.frame, entry.step, entry.time, {}, {}, std::size_t(run.nranks)};
        for (int r = 0; r < run.nranks; ++r) {
            const fs::path path = results_dir / frame_file_name(entry.frame, r);
            std::error_code ec;
            if (!fs::is_regular_file(path, ec)) {
                missing.missing_ranks.push_back(r);
                if (fs::exists(temp_path_of(path), ec))
                    missing.in_progress_ranks.push_back(r);
            }
        }
        if (missing.missing_ranks.empty()) {
            complete.push_back(entry);
            report.merged_frames.push_back(entry.frame);
        } else {
            report.missing_frames.push_back(std::move(missing));
        }
    }

    // 2. Every output under its temporary name.
    const fs::path out_dir = options.out_dir.empty() ? results_dir / "merged" : options.out_dir;
    const fs::path plots_dir = out_dir / kPlotsFolder;
    report.out_dir = out_dir;
    report.h5_path = out_dir / kH5Name;
    report.xdmf_path = out_dir / kXdmfName;
    Staging staging;
    staging.create_folder(out_dir);

    write_merged_h5(staging.add(report.h5_path), report.h5_path, results_dir, run, geometry,
                    complete, options);
    write_text_file(staging.add(report.xdmf_path), make_xdmf(run, geometry.id.size(), complete));

    std::vector<std::string> columns = {"step", "time"};
    columns.insert(columns.end(), run.history_columns.begin(), run.history_columns.end());
    const fs::path history = results_dir / kHistoryName;
    std::error_code ec;
    const bool have_history = fs::is_regular_file(history, ec);
    if (have_history) {
        report.history_path = out_dir / kHistoryName;
        const std::vector<std::string> header =
            copy_history(history, staging.add(report.history_path));
        if (!header.empty() && header != columns) {
            std::string found, expected;
            for (const std::string& c : header)
                found += (found.empty() ? "" : ",") + c;
            for (const std::string& c : columns)
                expected += (expected.empty() ? "" : ",") + c;
            fail_result(history, "header \"" + found +
                                     "\" differs from the columns of run.json (\"" + expected +
                                     "\")");
        }
    }

    staging.create_folder(plots_dir);
    for (const PlotScript& script : make_plot_scripts(columns)) {
        const fs::path path = plots_dir / (script.name + ".gp");
        write_text_file(staging.add(path), script.contents);
        report.plot_scripts.push_back(path);
    }

    // 3. Into place: the merged file first.
    staging.commit();

    // 4. Images (never fails the merge).
    make_plots(options, plots_dir, have_history, report);
    return report;
}

} // namespace dlsm
