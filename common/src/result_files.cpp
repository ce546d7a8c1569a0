// Per-rank frame files and atomic file replacement (result_files.hpp). Frame layout
// (docs/FORMATS.md):
//
//   / attributes: format = "dlsm-frame", version = 1, step (int64), time (float64, s),
//                 frame (int32), rank (int32), nranks (int32)
//   /id            int64   [n]     ascending global ids of the rank's owned particles
//   /displacement  float64 [n,3]   m        (present iff non-empty in FrameData)
//   /velocity      float64 [n,3]   m/s      (idem)
//   /strain        float64 [n,6]   Voigt xx yy zz yz xz xy (idem)
//   /damage        float32 [n]     broken/initial bonds, in [0, 1] (idem)
//   /broken_bonds  int32   [n]     ≥ 0 (present iff damage present)
#include "dlsm/common/result_files.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <limits>
#include <string_view>
#include <system_error>

#include "dlsm/common/error.hpp"
#include "h5_util.hpp"

namespace dlsm {

namespace fs = std::filesystem;

namespace {

constexpr const char* kFormat = "dlsm-frame";
constexpr std::string_view kFramesPrefix = "frames/";

std::string base_frame_name(int frame, int rank) {
    char buffer[64];
    std::snprintf(buffer, sizeof buffer, "frame_%06d.rank_%04d.h5", frame, rank);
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

// Checks a FrameData before it is written (a bug in the caller if this fails).
void check_frame(const FrameData& f, const std::string& name) {
    auto fail = [&](const std::string& message) {
        throw Error(ErrorCode::Internal, name + ": cannot write frame: " + message);
    };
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
    check_length(f.damage.size(), "damage");
    check_length(f.broken_bonds.size(), "broken_bonds");
    if (f.damage.empty() != f.broken_bonds.empty()) {
        fail("damage and broken_bonds must be both present or both empty");
    }
    for (std::size_t k = 0; k < n; ++k) {
        if (f.id[k] < 0)
            fail("id[" + std::to_string(k) + "] = " + std::to_string(f.id[k]) + " is negative");
        if (k > 0 && f.id[k] <= f.id[k - 1]) {
            fail("ids are not strictly ascending: id[" + std::to_string(k - 1) +
                 "] = " + std::to_string(f.id[k - 1]) + ", id[" + std::to_string(k) +
                 "] = " + std::to_string(f.id[k]));
        }
    }
    for (std::size_t k = 0; k < f.damage.size(); ++k) {
        if (!(f.damage[k] >= 0.0f && f.damage[k] <= 1.0f)) {
            fail("damage[" + std::to_string(k) + "] = " + std::to_string(f.damage[k]) +
                 " is not in [0, 1]");
        }
        if (f.broken_bonds[k] < 0) {
            fail("broken_bonds[" + std::to_string(k) + "] = " + std::to_string(f.broken_bonds[k]) +
                 " is negative");
        }
    }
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

void write_frame_h5(const fs::path& path, const FrameData& f) {
    check_frame(f, path.string());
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
        if (!f.strain.empty())
            h5::write_rows(root, "strain", f.strain);
        if (!f.damage.empty()) {
            h5::write_column(root, "damage", f.damage);
            h5::write_column(root, "broken_bonds", f.broken_bonds);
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

void write_file_atomic(const fs::path& path, const std::string& contents) {
    const std::string name = path.string();
    const fs::path tmp = h5::temp_path_of(path);
    const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
    if (fd < 0) {
        throw Error(ErrorCode::Io,
                    name + ": cannot create " + tmp.string() + ": " + std::strerror(errno));
    }
    auto fail = [&](const std::string& what, int err, bool opened) {
        if (opened)
            ::close(fd);
        std::error_code ec;
        fs::remove(tmp, ec);
        throw Error(ErrorCode::Io, name + ": " + what + ": " + std::strerror(err));
    };
    const char* data = contents.data();
    std::size_t left = contents.size();
    while (left > 0) {
        const ssize_t written = ::write(fd, data, left);
        if (written < 0) {
            if (errno == EINTR)
                continue;
            fail("cannot write " + tmp.string(), errno, true);
        }
        data += written;
        left -= static_cast<std::size_t>(written);
    }
    if (::fsync(fd) != 0)
        fail("cannot fsync " + tmp.string(), errno, true);
    if (::close(fd) != 0)
        fail("cannot close " + tmp.string(), errno, false);
    try {
        h5::commit_temp_file(tmp, path);
    } catch (...) {
        std::error_code ec;
        fs::remove(tmp, ec);
        throw;
    }
}

} // namespace dlsm
