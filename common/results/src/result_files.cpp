// Per-rank frame and geometry files, run.json, and atomic file replacement (result_files.hpp).
// Frame layout (docs/FORMATS.md):
//
//   / attributes: format = "dlsm-frame", version = 1, step (int64), time (float64, s),
//                 frame (int32), rank (int32), nranks (int32)
//   /id            int64   [n]     ascending global ids of the rank's owned particles
//   /displacement  float64 [n,3]   m        (present iff non-empty in FrameData)
//   /velocity      float64 [n,3]   m/s      (idem)
//   /strain        float64 [n,6]   Voigt xx yy zz yz xz xy (idem)
//   /damage        float32 [n]     broken/initial bonds, in [0, 1] (idem)
//   /broken_bonds  int32   [n]     ≥ 0 (present iff damage present)
//
// Geometry layout (format "dlsm-geometry", version 1):
//
//   / attributes: format, version, rank (int32), nranks (int32)
//   /id        int64   [n]    ascending global ids (the order of the rank's frames)
//   /position  float64 [n,3]  m, finite
//   /material  int32   [n]    ≥ 0
//   /volume    float64 [n]    m³, finite, > 0
#include "dlsm/results/result_files.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <limits>
#include <sstream>
#include <string_view>
#include <system_error>

#include <nlohmann/json.hpp>

#include "dlsm/base/atomic_file.hpp"
#include "dlsm/base/error.hpp"
#include "dlsm/base/time.hpp"
#include "dlsm/h5/h5_util.hpp"

namespace dlsm {

namespace fs = std::filesystem;

namespace {

constexpr const char* kFormat = "dlsm-frame";
constexpr const char* kGeometryFormat = "dlsm-geometry";
constexpr const char* kRunFormat = "dlsm-run";
constexpr const char* kRunFileName = "run.json";
constexpr std::string_view kFramesPrefix = "frames/";
constexpr std::size_t kChunkRows = 1 << 16; // rows a strain_rows or volume_rows call fills at most

std::string base_frame_name(int frame, int rank) {
    char buffer[64];
    std::snprintf(buffer, sizeof buffer, "frame_%06d.rank_%04d.h5", frame, rank);
    return buffer;
}

std::string base_geometry_name(int rank) {
    char buffer[64];
    std::snprintf(buffer, sizeof buffer, "geometry.rank_%04d.h5", rank);
    return buffer;
}

// Parses a run of 1..9 decimal digits at the front of `s` (and removes it).
std::optional<int> take_number(std::string_view& s) {
    std::size_t n = 0;
    while (n < s.size() && n < 10 && s[n] >= '0' && s[n] <= '9')
        ++n;
    if (n == 0 || n > 9)
        return std::nullopt;
    int value = 0;
    const auto [ptr, ec] = std::from_chars(s.data(), s.data() + n, value);
    if (ec != std::errc() || ptr != s.data() + n)
        return std::nullopt;
    s.remove_prefix(n);
    return value;
}

bool take_literal(std::string_view& s, std::string_view literal) {
    if (!s.starts_with(literal))
        return false;
    s.remove_prefix(literal.size());
    return true;
}

// Row k of a frame's damage and broken-bond count.
template <class Fail>
void check_damage(float damage, std::int32_t broken, std::size_t k, const Fail& fail) {
    if (!(damage >= 0.0f && damage <= 1.0f)) {
        fail("damage[" + std::to_string(k) + "] = " + std::to_string(damage) + " is not in [0, 1]");
    }
    if (broken < 0) {
        fail("broken_bonds[" + std::to_string(k) + "] = " + std::to_string(broken) +
             " is negative");
    }
}

// The error a frame the writer refuses throws (`name`: the file).
auto frame_failure(const std::string& name) {
    return [name](const std::string& message) {
        throw Error(ErrorCode::Internal, name + ": cannot write frame: " + message);
    };
}

// Checks a frame before it is written (a bug in the caller if this fails); damage given as a
// row function is checked as it is written.
void check_frame(const FrameView& f, const std::string& name) {
    const auto fail = frame_failure(name);
    if (f.nranks < 1)
        fail("nranks = " + std::to_string(f.nranks) + " is not ≥ 1");
    if (f.rank < 0 || f.rank >= f.nranks) {
        fail("rank = " + std::to_string(f.rank) + " is not in [0, " + std::to_string(f.nranks) +
             ")");
    }
    if (f.frame < 0)
        fail("frame = " + std::to_string(f.frame) + " is negative");
    if (f.step < 0)
        fail("step = " + std::to_string(f.step) + " is negative");
    if (!std::isfinite(f.time))
        fail("time is not finite");
    const std::size_t n = f.size();
    auto check_length = [&](std::size_t size, const char* field) {
        if (size != 0 && size != n) {
            fail(std::string(field) + " has " + std::to_string(size) + " entries, id has " +
                 std::to_string(n));
        }
    };
    check_length(f.displacement.size(), "displacement");
    check_length(f.velocity.size(), "velocity");
    check_length(f.strain.size(), "strain");
    if (!f.strain.empty() && f.strain_rows)
        fail("strain is given both as rows and as a row function");
    check_length(f.damage.size(), "damage");
    check_length(f.broken_bonds.size(), "broken_bonds");
    if (f.damage.empty() != f.broken_bonds.empty()) {
        fail("damage and broken_bonds must be both present or both empty");
    }
    if (!f.damage.empty() && f.damage_rows)
        fail("damage is given both as rows and as a row function");
    for (std::size_t k = 0; k < n; ++k) {
        if (f.id[k] < 0)
            fail("id[" + std::to_string(k) + "] = " + std::to_string(f.id[k]) + " is negative");
        if (k > 0 && f.id[k] <= f.id[k - 1]) {
            fail("ids are not strictly ascending: id[" + std::to_string(k - 1) +
                 "] = " + std::to_string(f.id[k - 1]) + ", id[" + std::to_string(k) +
                 "] = " + std::to_string(f.id[k]));
        }
    }
    for (std::size_t k = 0; k < f.damage.size(); ++k)
        check_damage(f.damage[k], f.broken_bonds[k], k, fail);
}

int int32_attribute(const h5::Group& root, const char* name) {
    const std::int64_t value = h5::read_attribute_int(root, name);
    if (value < std::numeric_limits<std::int32_t>::min() ||
        value > std::numeric_limits<std::int32_t>::max()) {
        root.fail("attribute \"" + std::string(name) + "\" of / = " + std::to_string(value) +
                  " is outside the range of int32");
    }
    return static_cast<int>(value);
}

// A cell volume must be finite and > 0 (row k of the geometry).
template <class Fail> void check_volume(double v, std::size_t k, const Fail& fail) {
    if (!(std::isfinite(v) && v > 0))
        fail("volume[" + std::to_string(k) + "] = " + std::to_string(v) + " is not finite and > 0");
}

// The error a geometry the writer refuses throws (`name`: the file).
auto geometry_failure(const std::string& name) {
    return [name](const std::string& message) {
        throw Error(ErrorCode::Internal, name + ": cannot write geometry: " + message);
    };
}

// Checks a geometry before it is written (a bug in the caller if this fails); volumes given as
// a row function are checked as they are written.
void check_geometry(const GeometryView& g, const std::string& name) {
    const auto fail = geometry_failure(name);
    if (g.nranks < 1)
        fail("nranks = " + std::to_string(g.nranks) + " is not ≥ 1");
    if (g.rank < 0 || g.rank >= g.nranks) {
        fail("rank = " + std::to_string(g.rank) + " is not in [0, " + std::to_string(g.nranks) +
             ")");
    }
    const std::size_t n = g.size();
    auto check_length = [&](std::size_t size, const char* field) {
        if (size != n) {
            fail(std::string(field) + " has " + std::to_string(size) + " entries, id has " +
                 std::to_string(n));
        }
    };
    check_length(g.position.size(), "position");
    check_length(g.material.size(), "material");
    if (g.volume_rows) {
        if (!g.volume.empty())
            fail("volume is given both as rows and as a row function");
    } else {
        check_length(g.volume.size(), "volume");
    }
    for (std::size_t k = 0; k < n; ++k) {
        const std::string row = "[" + std::to_string(k) + "]";
        if (g.id[k] < 0)
            fail("id" + row + " = " + std::to_string(g.id[k]) + " is negative");
        if (k > 0 && g.id[k] <= g.id[k - 1]) {
            fail("ids are not strictly ascending: id[" + std::to_string(k - 1) + "] = " +
                 std::to_string(g.id[k - 1]) + ", id" + row + " = " + std::to_string(g.id[k]));
        }
        for (double x : g.position[k]) {
            if (!std::isfinite(x))
                fail("position" + row + " is not finite");
        }
        if (g.material[k] < 0)
            fail("material" + row + " = " + std::to_string(g.material[k]) + " is negative");
        if (!g.volume_rows)
            check_volume(g.volume[k], k, fail);
    }
}

// ---------------------------------------------------------------------------------------------
// run.json

using nlohmann::json;

constexpr std::array<std::pair<const char*, RunStatus>, 4> kRunStatuses{{
    {"running", RunStatus::Running},
    {"completed", RunStatus::Completed},
    {"interrupted", RunStatus::Interrupted},
    {"failed", RunStatus::Failed},
}};
constexpr std::array<Field, 4> kAllFields{Field::Displacement, Field::Velocity, Field::Strain,
                                          Field::Damage};

// Reads the keys of one JSON object of run.json; every failure throws
// Error(InvalidResult, "<file>: <where>key \"k\" <what>").
class ManifestReader {
public:
    ManifestReader(const json& object, std::string file, std::string where)
        : object_(object), file_(std::move(file)), where_(std::move(where)) {}

    [[noreturn]] void fail(const std::string& message) const {
        throw Error(ErrorCode::InvalidResult, file_ + ": " + message);
    }
    [[noreturn]] void fail_key(const std::string& key, const std::string& message) const {
        fail(where_ + "key \"" + key + "\" " + message);
    }
    bool has(const std::string& key) const { return object_.contains(key); }
    const json& at(const std::string& key) const {
        const auto it = object_.find(key);
        if (it == object_.end())
            fail(where_ + "missing key \"" + key + "\"");
        return *it;
    }
    std::int64_t integer(const std::string& key, std::int64_t min, std::int64_t max) const {
        return integer_value(at(key), key, min, max);
    }
    std::int64_t integer_value(const json& v, const std::string& key, std::int64_t min,
                               std::int64_t max) const {
        if (!v.is_number_integer())
            fail_key(key, "must be an integer, found " + v.dump());
        if (v.is_number_unsigned() && v.get<std::uint64_t>() > static_cast<std::uint64_t>(max)) {
            fail_key(key, "= " + v.dump() + " is above " + std::to_string(max));
        }
        const std::int64_t value = v.get<std::int64_t>();
        if (value < min || value > max) {
            fail_key(key, "= " + std::to_string(value) + " is not in [" + std::to_string(min) +
                              ", " + std::to_string(max) + "]");
        }
        return value;
    }
    double number(const std::string& key, double min) const {
        const json& v = at(key);
        if (!v.is_number())
            fail_key(key, "must be a number, found " + v.dump());
        const double value = v.get<double>();
        if (!std::isfinite(value) || value < min)
            fail_key(key, "= " + v.dump() + " is not a finite number ≥ " + json(min).dump());
        return value;
    }
    std::string string(const std::string& key) const {
        const json& v = at(key);
        if (!v.is_string())
            fail_key(key, "must be a string, found " + v.dump());
        return v.get<std::string>();
    }
    const json& array(const std::string& key) const {
        const json& v = at(key);
        if (!v.is_array())
            fail_key(key, "must be an array, found " + v.dump());
        return v;
    }

private:
    const json& object_;
    std::string file_;
    std::string where_;
};

RunManifest manifest_from_json(const json& doc, const std::string& file) {
    ManifestReader r(doc, file, "");
    if (!doc.is_object())
        r.fail("not a dlsm run manifest (the top level is not a JSON object)");
    if (!doc.contains("format"))
        r.fail("not a dlsm run manifest (no \"format\" key)");
    if (!doc["format"].is_string() || doc["format"].get<std::string>() != kRunFormat) {
        r.fail("not a dlsm run manifest (format = " + doc["format"].dump() + ", expected \"" +
               kRunFormat + "\")");
    }
    {
        const json& v = r.at("version");
        if (!v.is_number_integer())
            r.fail_key("version", "must be an integer, found " + v.dump());
        if ((v.is_number_unsigned() && v.get<std::uint64_t>() > kRunManifestVersion) ||
            (!v.is_number_unsigned() && v.get<std::int64_t>() > kRunManifestVersion)) {
            r.fail("format version " + v.dump() + " is newer than the newest supported version " +
                   std::to_string(kRunManifestVersion) + " (update dlsm to read it)");
        }
        if (v.get<std::int64_t>() < 1)
            r.fail("invalid format version " + v.dump());
    }
    constexpr std::int64_t kIntMax = std::numeric_limits<std::int32_t>::max();
    constexpr std::int64_t kI64Max = std::numeric_limits<std::int64_t>::max();
    RunManifest m;
    m.model = r.string("model");
    m.nranks = static_cast<int>(r.integer("nranks", 1, kIntMax));
    {
        const json& d = r.array("decomposition");
        if (d.size() != 3)
            r.fail_key("decomposition", "must hold 3 integers (npx, npy, npz), found " + d.dump());
        std::int64_t product = 1;
        for (std::size_t k = 0; k < 3; ++k) {
            m.decomposition[k] = static_cast<int>(
                r.integer_value(d[k], "decomposition[" + std::to_string(k) + "]", 1, kIntMax));
            product *= m.decomposition[k];
            if (product > kIntMax)
                break;
        }
        if (product != m.nranks) {
            r.fail_key("decomposition", "= " + d.dump() + " is not a grid of nranks = " +
                                            std::to_string(m.nranks) + " processes");
        }
    }
    m.threads = static_cast<int>(r.integer("threads", 1, kIntMax));
    m.particles = r.integer("particles", 0, kI64Max);
    m.bonds = r.integer("bonds", 0, kI64Max);
    m.dt = r.number("dt", 0);
    m.dt_critical = r.number("dt_critical", 0);
    m.steps = r.integer("steps", 0, kI64Max);
    {
        const json& fields = r.array("fields");
        bool broken_bonds = false;
        for (std::size_t k = 0; k < fields.size(); ++k) {
            const std::string where = "fields[" + std::to_string(k) + "]";
            if (!fields[k].is_string())
                r.fail_key(where, "must be a string, found " + fields[k].dump());
            const std::string name = fields[k].get<std::string>();
            if (name == "broken_bonds") {
                broken_bonds = true;
                continue;
            }
            const auto it = std::find_if(kAllFields.begin(), kAllFields.end(),
                                         [&](Field f) { return name == to_string(f); });
            if (it == kAllFields.end()) {
                r.fail_key(where, "= \"" + name +
                                      "\" is not a field (displacement, velocity, strain, damage)");
            }
            if (m.has_field(*it))
                r.fail_key(where, "= \"" + name + "\" is listed twice");
            m.fields.push_back(*it);
        }
        if (broken_bonds && !m.has_field(Field::Damage))
            r.fail_key("fields", "lists \"broken_bonds\" without \"damage\"");
    }
    {
        const json& frames = r.array("frames");
        for (std::size_t k = 0; k < frames.size(); ++k) {
            const std::string where = "frames[" + std::to_string(k) + "]";
            if (!frames[k].is_object())
                r.fail_key(where,
                           "must be an object {frame, step, time}, found " + frames[k].dump());
            const ManifestReader e(frames[k], file, where + ": ");
            RunFrame f;
            f.frame = static_cast<int>(e.integer("frame", 0, kIntMax));
            f.step = e.integer("step", 0, m.steps);
            const json& t = e.at("time");
            if (!t.is_number() || !std::isfinite(t.get<double>()))
                e.fail_key("time", "must be a finite number, found " + t.dump());
            f.time = t.get<double>();
            if (!m.frames.empty() &&
                (f.frame <= m.frames.back().frame || f.step <= m.frames.back().step)) {
                r.fail_key(where, "= " + frames[k].dump() +
                                      ": frame and step must increase from entry to entry");
            }
            m.frames.push_back(f);
        }
    }
    {
        const json& columns = r.array("history_columns");
        for (std::size_t k = 0; k < columns.size(); ++k) {
            if (!columns[k].is_string()) {
                r.fail_key("history_columns[" + std::to_string(k) + "]",
                           "must be a string, found " + columns[k].dump());
            }
            m.history_columns.push_back(columns[k].get<std::string>());
        }
    }
    {
        const std::string status = r.string("status");
        const auto it = std::find_if(kRunStatuses.begin(), kRunStatuses.end(),
                                     [&](const auto& p) { return status == p.first; });
        if (it == kRunStatuses.end()) {
            r.fail_key("status", "= \"" + status +
                                     "\" is not one of running, completed, interrupted, failed");
        }
        m.status = it->second;
    }
    m.frames_written = static_cast<int>(
        r.integer("frames_written", 0, static_cast<std::int64_t>(m.frames.size())));
    m.started = r.string("started");
    if (r.has("finished"))
        m.finished = r.string("finished");
    if (r.has("message"))
        m.message = r.string("message");
    return m;
}

json manifest_to_json(const RunManifest& m) {
    json doc = json::object();
    doc["format"] = kRunFormat;
    doc["version"] = kRunManifestVersion;
    doc["model"] = m.model;
    doc["nranks"] = m.nranks;
    doc["decomposition"] = m.decomposition;
    doc["threads"] = m.threads;
    doc["particles"] = m.particles;
    doc["bonds"] = m.bonds;
    doc["dt"] = m.dt;
    doc["dt_critical"] = m.dt_critical;
    doc["steps"] = m.steps;
    json fields = json::array();
    for (Field f : m.fields)
        fields.push_back(to_string(f));
    doc["fields"] = fields;
    json frames = json::array();
    for (const RunFrame& f : m.frames)
        frames.push_back({{"frame", f.frame}, {"step", f.step}, {"time", f.time}});
    doc["frames"] = frames;
    doc["history_columns"] = m.history_columns;
    doc["status"] = to_string(m.status);
    doc["frames_written"] = m.frames_written;
    doc["started"] = m.started;
    if (m.finished)
        doc["finished"] = *m.finished;
    if (m.message)
        doc["message"] = *m.message;
    return doc;
}

} // namespace

fs::path frame_file_name(int frame, int rank) {
    if (frame < 0 || rank < 0) {
        throw Error(ErrorCode::Internal, "frame_file_name: negative frame " +
                                             std::to_string(frame) + " or rank " +
                                             std::to_string(rank));
    }
    return fs::path("frames") / base_frame_name(frame, rank);
}

std::optional<std::pair<int, int>> parse_frame_file_name(const std::string& file_name) {
    std::string_view s = file_name;
    if (s.starts_with(kFramesPrefix))
        s.remove_prefix(kFramesPrefix.size());
    const std::string_view base = s;
    if (!take_literal(s, "frame_"))
        return std::nullopt;
    const std::optional<int> frame = take_number(s);
    if (!frame || !take_literal(s, ".rank_"))
        return std::nullopt;
    const std::optional<int> rank = take_number(s);
    if (!rank || s != ".h5")
        return std::nullopt;
    // Exactly the canonical spelling (zero padding, no extra leading zeros).
    if (base != base_frame_name(*frame, *rank))
        return std::nullopt;
    return std::pair{*frame, *rank};
}

FrameView view_of(const FrameData& f) {
    FrameView v;
    v.step = f.step;
    v.time = f.time;
    v.frame = f.frame;
    v.rank = f.rank;
    v.nranks = f.nranks;
    v.id = f.id;
    v.displacement = f.displacement;
    v.velocity = f.velocity;
    v.strain = f.strain;
    v.damage = f.damage;
    v.broken_bonds = f.broken_bonds;
    return v;
}

void write_frame_h5(const fs::path& path, const FrameData& f) {
    write_frame_h5(path, view_of(f));
}

void write_frame_h5(const fs::path& path, const FrameView& f) {
    check_frame(f, path.string());
    const std::size_t n = f.size();
    h5::write_file_atomic_h5(path, ErrorCode::InvalidResult, [&](const h5::Group& root) {
        h5::write_attribute_string(root, "format", kFormat);
        h5::write_attribute_i32(root, "version", kFrameFormatVersion);
        h5::write_attribute_i64(root, "step", f.step);
        h5::write_attribute_f64(root, "time", f.time);
        h5::write_attribute_i32(root, "frame", f.frame);
        h5::write_attribute_i32(root, "rank", f.rank);
        h5::write_attribute_i32(root, "nranks", f.nranks);
        h5::write_column(root, "id", f.id);
        if (!f.displacement.empty())
            h5::write_rows(root, "displacement", f.displacement);
        if (!f.velocity.empty())
            h5::write_rows(root, "velocity", f.velocity);
        if (!f.strain.empty()) {
            h5::write_rows(root, "strain", f.strain);
        } else if (f.strain_rows) {
            h5::write_chunked<double, 6>(root, "strain", n, kChunkRows, f.strain_rows);
        }
        if (!f.damage.empty()) {
            h5::write_column(root, "damage", f.damage);
            h5::write_column(root, "broken_bonds", f.broken_bonds);
        } else if (f.damage_rows) {
            // (each dataset asks for the rows once; the other column's chunk is scratch)
            const auto fail = frame_failure(path.string());
            std::vector<float> damage;
            std::vector<std::int32_t> broken;
            auto rows = [&](std::size_t first, std::size_t count) {
                damage.resize(count);
                broken.resize(count);
                f.damage_rows(first, damage, broken);
                for (std::size_t k = 0; k < count; ++k)
                    check_damage(damage[k], broken[k], first + k, fail);
            };
            h5::write_chunked<float>(root, "damage", n, kChunkRows,
                                     [&](std::size_t first, std::span<float> out) {
                                         rows(first, out.size());
                                         std::copy(damage.begin(), damage.end(), out.begin());
                                     });
            h5::write_chunked<std::int32_t>(root, "broken_bonds", n, kChunkRows,
                                            [&](std::size_t first, std::span<std::int32_t> out) {
                                                rows(first, out.size());
                                                std::copy(broken.begin(), broken.end(),
                                                          out.begin());
                                            });
        }
    });
}

FrameData read_frame_h5(const fs::path& path) {
    const h5::File file = h5::open_file(path, ErrorCode::InvalidResult);
    const h5::Group root = file.root();
    h5::check_format(root, kFormat, "dlsm frame", kFrameFormatVersion);

    FrameData f;
    f.step = h5::read_attribute_int(root, "step");
    f.time = h5::read_attribute_float(root, "time");
    f.frame = int32_attribute(root, "frame");
    f.rank = int32_attribute(root, "rank");
    f.nranks = int32_attribute(root, "nranks");
    if (f.step < 0)
        root.fail("attribute \"step\" of / = " + std::to_string(f.step) + " is negative");
    if (!std::isfinite(f.time))
        root.fail("attribute \"time\" of / is not finite");
    if (f.frame < 0)
        root.fail("attribute \"frame\" of / = " + std::to_string(f.frame) + " is negative");
    if (f.nranks < 1)
        root.fail("attribute \"nranks\" of / = " + std::to_string(f.nranks) + " is not ≥ 1");
    if (f.rank < 0 || f.rank >= f.nranks) {
        root.fail("attribute \"rank\" of / = " + std::to_string(f.rank) + " is not in [0, " +
                  std::to_string(f.nranks) + ")");
    }

    f.id = h5::read_column<std::int64_t>(root, "id");
    for (std::size_t k = 0; k < f.id.size(); ++k) {
        if (f.id[k] < 0) {
            root.fail("dataset /id[" + std::to_string(k) + "] = " + std::to_string(f.id[k]) +
                      " is negative");
        }
        if (k > 0 && f.id[k] <= f.id[k - 1]) {
            root.fail("dataset /id is not strictly ascending: /id[" + std::to_string(k - 1) +
                      "] = " + std::to_string(f.id[k - 1]) + ", /id[" + std::to_string(k) +
                      "] = " + std::to_string(f.id[k]));
        }
    }
    const h5::ExpectedRows n{f.size(), "/id"};
    if (h5::has_link(root, "displacement")) {
        f.displacement = h5::read_rows<double, 3>(root, "displacement", n);
    }
    if (h5::has_link(root, "velocity"))
        f.velocity = h5::read_rows<double, 3>(root, "velocity", n);
    if (h5::has_link(root, "strain"))
        f.strain = h5::read_rows<double, 6>(root, "strain", n);
    const bool has_damage = h5::has_link(root, "damage");
    if (has_damage != h5::has_link(root, "broken_bonds")) {
        root.fail(has_damage ? "dataset /damage is present without dataset /broken_bonds"
                             : "dataset /broken_bonds is present without dataset /damage");
    }
    if (has_damage) {
        f.damage = h5::read_column<float>(root, "damage", n);
        f.broken_bonds = h5::read_column<std::int32_t>(root, "broken_bonds", n);
        for (std::size_t k = 0; k < f.damage.size(); ++k) {
            if (!(f.damage[k] >= 0.0f && f.damage[k] <= 1.0f)) {
                root.fail("dataset /damage[" + std::to_string(k) +
                          "] = " + std::to_string(f.damage[k]) + " is not in [0, 1]");
            }
            if (f.broken_bonds[k] < 0) {
                root.fail("dataset /broken_bonds[" + std::to_string(k) +
                          "] = " + std::to_string(f.broken_bonds[k]) + " is negative");
            }
        }
    }
    return f;
}

// ---------------------------------------------------------------------------------------------
// Geometry files

fs::path geometry_file_name(int rank) {
    if (rank < 0) {
        throw Error(ErrorCode::Internal,
                    "geometry_file_name: negative rank " + std::to_string(rank));
    }
    return fs::path("frames") / base_geometry_name(rank);
}

std::optional<int> parse_geometry_file_name(const std::string& file_name) {
    std::string_view s = file_name;
    if (s.starts_with(kFramesPrefix))
        s.remove_prefix(kFramesPrefix.size());
    const std::string_view base = s;
    if (!take_literal(s, "geometry.rank_"))
        return std::nullopt;
    const std::optional<int> rank = take_number(s);
    if (!rank || s != ".h5")
        return std::nullopt;
    if (base != base_geometry_name(*rank))
        return std::nullopt;
    return *rank;
}

void write_geometry_h5(const fs::path& path, const GeometryData& g) {
    GeometryView v;
    v.rank = g.rank;
    v.nranks = g.nranks;
    v.id = g.id;
    v.position = g.position;
    v.material = g.material;
    v.volume = g.volume;
    write_geometry_h5(path, v);
}

void write_geometry_h5(const fs::path& path, const GeometryView& g) {
    check_geometry(g, path.string());
    h5::write_file_atomic_h5(path, ErrorCode::InvalidResult, [&](const h5::Group& root) {
        h5::write_attribute_string(root, "format", kGeometryFormat);
        h5::write_attribute_i32(root, "version", kGeometryFormatVersion);
        h5::write_attribute_i32(root, "rank", g.rank);
        h5::write_attribute_i32(root, "nranks", g.nranks);
        h5::write_column(root, "id", g.id);
        h5::write_rows(root, "position", g.position);
        h5::write_column(root, "material", g.material);
        if (g.volume_rows) {
            h5::write_chunked<double>(root, "volume", g.size(), kChunkRows,
                                      [&, fail = geometry_failure(path.string())](
                                          std::size_t first, std::span<double> out) {
                                          g.volume_rows(first, out);
                                          for (std::size_t k = 0; k < out.size(); ++k)
                                              check_volume(out[k], first + k, fail);
                                      });
        } else {
            h5::write_column(root, "volume", g.volume);
        }
    });
}

GeometryData read_geometry_h5(const fs::path& path) {
    const h5::File file = h5::open_file(path, ErrorCode::InvalidResult);
    const h5::Group root = file.root();
    h5::check_format(root, kGeometryFormat, "dlsm geometry", kGeometryFormatVersion);

    GeometryData g;
    g.rank = int32_attribute(root, "rank");
    g.nranks = int32_attribute(root, "nranks");
    if (g.nranks < 1)
        root.fail("attribute \"nranks\" of / = " + std::to_string(g.nranks) + " is not ≥ 1");
    if (g.rank < 0 || g.rank >= g.nranks) {
        root.fail("attribute \"rank\" of / = " + std::to_string(g.rank) + " is not in [0, " +
                  std::to_string(g.nranks) + ")");
    }
    g.id = h5::read_column<std::int64_t>(root, "id");
    const h5::ExpectedRows n{g.size(), "/id"};
    g.position = h5::read_rows<double, 3>(root, "position", n);
    g.material = h5::read_column<std::int32_t>(root, "material", n);
    g.volume = h5::read_column<double>(root, "volume", n);
    for (std::size_t k = 0; k < g.size(); ++k) {
        const std::string row = "[" + std::to_string(k) + "]";
        if (g.id[k] < 0)
            root.fail("dataset /id" + row + " = " + std::to_string(g.id[k]) + " is negative");
        if (k > 0 && g.id[k] <= g.id[k - 1]) {
            root.fail("dataset /id is not strictly ascending: /id[" + std::to_string(k - 1) +
                      "] = " + std::to_string(g.id[k - 1]) + ", /id" + row + " = " +
                      std::to_string(g.id[k]));
        }
        for (double x : g.position[k]) {
            if (!std::isfinite(x))
                root.fail("dataset /position" + row + " is not finite");
        }
        if (g.material[k] < 0) {
            root.fail("dataset /material" + row + " = " + std::to_string(g.material[k]) +
                      " is negative");
        }
        if (!(std::isfinite(g.volume[k]) && g.volume[k] > 0)) {
            root.fail("dataset /volume" + row + " = " + std::to_string(g.volume[k]) +
                      " is not finite and > 0");
        }
    }
    return g;
}

// ---------------------------------------------------------------------------------------------
// run.json

const char* to_string(RunStatus status) {
    for (const auto& [name, value] : kRunStatuses) {
        if (value == status)
            return name;
    }
    return "unknown";
}

bool RunManifest::has_field(Field f) const {
    return std::find(fields.begin(), fields.end(), f) != fields.end();
}

RunManifest read_run_manifest(const fs::path& results_dir) {
    const fs::path path = results_dir / kRunFileName;
    const std::string name = path.string();
    std::ifstream in(path, std::ios::binary);
    if (!in)
        throw Error(ErrorCode::Io, name + ": cannot open: " + std::strerror(errno));
    std::ostringstream text;
    text << in.rdbuf();
    if (in.bad())
        throw Error(ErrorCode::Io, name + ": cannot read: " + std::strerror(errno));
    json doc;
    try {
        doc = json::parse(text.str());
    } catch (const json::parse_error& e) {
        std::string what = e.what();
        // Drop nlohmann's "[json.exception.parse_error.101] " prefix.
        if (const auto end = what.find("] "); what.starts_with("[json.") && end != what.npos)
            what.erase(0, end + 2);
        throw Error(ErrorCode::InvalidResult,
                    name + ": not a dlsm run manifest (invalid JSON: " + what + ")");
    }
    return manifest_from_json(doc, name);
}

void write_run_manifest(const fs::path& results_dir, const RunManifest& manifest) {
    const fs::path path = results_dir / kRunFileName;
    const json doc = manifest_to_json(manifest);
    try {
        manifest_from_json(doc, path.string());
    } catch (const Error& e) {
        throw Error(ErrorCode::Internal, std::string("cannot write run.json: ") + e.what());
    }
    std::error_code ec;
    fs::create_directories(results_dir, ec);
    if (ec) {
        throw Error(ErrorCode::Io, path.string() + ": cannot create folder " +
                                       results_dir.string() + ": " + ec.message());
    }
    write_file_atomic(path, doc.dump(2) + "\n");
}

bool record_run_end(const fs::path& results_dir, RunStatus status, const std::string& message) {
    std::error_code ec;
    if (!fs::is_regular_file(results_dir / kRunFileName, ec))
        return false;
    RunManifest m;
    try {
        m = read_run_manifest(results_dir);
    } catch (const Error&) {
        return false;
    }
    if (m.status != RunStatus::Running)
        return false;
    m.status = status;
    m.finished = utc_now_seconds();
    m.message = message;
    write_run_manifest(results_dir, m);
    return true;
}

} // namespace dlsm
