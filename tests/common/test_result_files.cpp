// Frame files (names, round trips, writer checks, one test per class of bad file) and
// write_file_atomic.
#include <hdf5.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <span>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

#include <catch2/catch.hpp>

#include "../support/expect_error.hpp"
#include "../support/same_bits.hpp"
#include "../support/temp_dir.hpp"
#include "dlsm/base/atomic_file.hpp"
#include "dlsm/base/error.hpp"
#include "dlsm/model/model_data.hpp"
#include "dlsm/results/result_files.hpp"

namespace fs = std::filesystem;
using Catch::Matchers::Contains;
using dlsm::Error;
using dlsm::ErrorCode;
using dlsm::FrameData;

namespace {

// Every file name under `dir`, recursively, relative to it.
std::vector<std::string> files_under(const fs::path& dir) {
    std::vector<std::string> out;
    for (const auto& entry : fs::recursive_directory_iterator(dir)) {
        if (entry.is_regular_file())
            out.push_back(fs::relative(entry.path(), dir).string());
    }
    std::sort(out.begin(), out.end());
    return out;
}

FrameData full_frame(std::size_t n) {
    FrameData f;
    f.step = 123456789012LL;
    f.time = 1.0 / 3.0;
    f.frame = 12;
    f.rank = 3;
    f.nranks = 4;
    for (std::size_t k = 0; k < n; ++k) {
        const double x = static_cast<double>(k);
        f.id.push_back(static_cast<std::int64_t>(5 + 3 * k));
        f.displacement.push_back({x * 1e-7, -x, std::nextafter(x, -1.0)});
        f.velocity.push_back({1.0 / (x + 1), 0.0, -0.0});
        f.strain.push_back({x, 2 * x, 3 * x, 1e-310, -x, 0.5});
        f.damage.push_back(static_cast<float>(k % 5) / 4.0f);
        f.broken_bonds.push_back(static_cast<std::int32_t>(k % 7));
    }
    return f;
}

void check_same(const FrameData& a, const FrameData& b) {
    CHECK(a.step == b.step);
    // bit for bit: NOLINTNEXTLINE(bugprone-suspicious-memory-comparison)
    CHECK(std::memcmp(&a.time, &b.time, sizeof(double)) == 0);
    CHECK(a.frame == b.frame);
    CHECK(a.rank == b.rank);
    CHECK(a.nranks == b.nranks);
    CHECK(same_bits(a.id, b.id));
    CHECK(same_bits(a.displacement, b.displacement));
    CHECK(same_bits(a.velocity, b.velocity));
    CHECK(same_bits(a.strain, b.strain));
    CHECK(same_bits(a.damage, b.damage));
    CHECK(same_bits(a.broken_bonds, b.broken_bonds));
}

// Raw HDF5 edits of a written frame file.
struct RawFile {
    hid_t id;
    explicit RawFile(const fs::path& path) : id(H5Fopen(path.c_str(), H5F_ACC_RDWR, H5P_DEFAULT)) {
        REQUIRE(id >= 0);
    }
    ~RawFile() { H5Fclose(id); }

    void remove(const char* name) { REQUIRE(H5Ldelete(id, name, H5P_DEFAULT) >= 0); }

    template <class T>
    void dataset(const char* name, hid_t file_type, hid_t memory_type, std::vector<hsize_t> dims,
                 const std::vector<T>& values) {
        const hid_t space = H5Screate_simple(static_cast<int>(dims.size()), dims.data(), nullptr);
        const hid_t ds =
            H5Dcreate2(id, name, file_type, space, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
        REQUIRE(ds >= 0);
        if (!values.empty()) {
            REQUIRE(H5Dwrite(ds, memory_type, H5S_ALL, H5S_ALL, H5P_DEFAULT, values.data()) >= 0);
        }
        H5Dclose(ds);
        H5Sclose(space);
    }

    void int_attribute(const char* name, int value) {
        if (H5Aexists(id, name) > 0)
            REQUIRE(H5Adelete(id, name) >= 0);
        const hid_t space = H5Screate(H5S_SCALAR);
        const hid_t a = H5Acreate2(id, name, H5T_STD_I32LE, space, H5P_DEFAULT, H5P_DEFAULT);
        REQUIRE(H5Awrite(a, H5T_NATIVE_INT, &value) >= 0);
        H5Aclose(a);
        H5Sclose(space);
    }
};

fs::path written_frame(const TempDir& dir, std::size_t n = 4) {
    fs::path path = dir.path / dlsm::frame_file_name(12, 3);
    dlsm::write_frame_h5(path, full_frame(n));
    return path;
}

} // namespace

// ---------------------------------------------------------------------------------------------
// Names

TEST_CASE("frame_file_name", "[result_files]") {
    CHECK(dlsm::frame_file_name(12, 3) == fs::path("frames/frame_000012.rank_0003.h5"));
    CHECK(dlsm::frame_file_name(0, 0) == fs::path("frames/frame_000000.rank_0000.h5"));
    CHECK(dlsm::frame_file_name(1234567, 12345) == fs::path("frames/frame_1234567.rank_12345.h5"));
    error_of([] { dlsm::frame_file_name(-1, 0); }, ErrorCode::Internal);
    error_of([] { dlsm::frame_file_name(0, -1); }, ErrorCode::Internal);
}

TEST_CASE("parse_frame_file_name accepts the frame file pattern", "[result_files]") {
    using P = std::pair<int, int>;
    CHECK(dlsm::parse_frame_file_name("frame_000012.rank_0003.h5") == P{12, 3});
    CHECK(dlsm::parse_frame_file_name("frames/frame_000012.rank_0003.h5") == P{12, 3});
    CHECK(dlsm::parse_frame_file_name("frame_000000.rank_0000.h5") == P{0, 0});
    CHECK(dlsm::parse_frame_file_name("frame_1234567.rank_12345.h5") == P{1234567, 12345});
    for (const int frame : {0, 7, 999999, 1000000, 123456789}) {
        for (const int rank : {0, 9, 9999, 10000}) {
            CHECK(dlsm::parse_frame_file_name(dlsm::frame_file_name(frame, rank).string()) ==
                  P{frame, rank});
            CHECK(dlsm::parse_frame_file_name(
                      dlsm::frame_file_name(frame, rank).filename().string()) == P{frame, rank});
        }
    }
}

TEST_CASE("parse_frame_file_name refuses every other name", "[result_files]") {
    for (const char* name : {
             "",
             "frames/",
             "frame_000012.rank_0003.h5.tmp",
             "frames/frame_000012.rank_0003.h5.tmp",
             "frame_000012.rank_0003.h5x",
             "frame_000012.rank_0003.h",
             "frame_000012.rank_0003",
             "frame_12.rank_3.h5",
             "frame_00012.rank_0003.h5",
             "frame_000012.rank_003.h5",
             "frame_0000012.rank_0003.h5",
             "frame_000012.rank_00003.h5",
             "frame_-00012.rank_0003.h5",
             "frame_+00012.rank_0003.h5",
             "frame_ 00012.rank_0003.h5",
             "frame_00001a.rank_0003.h5",
             "frame_9999999999.rank_0003.h5",
             "Frame_000012.rank_0003.h5",
             "frame_000012_rank_0003.h5",
             "frame_000012.rank_0003.H5",
             "other/frame_000012.rank_0003.h5",
             "/frames/frame_000012.rank_0003.h5",
             "frames/frames/frame_000012.rank_0003.h5",
             "./frame_000012.rank_0003.h5",
             " frame_000012.rank_0003.h5",
             "history.csv",
         }) {
        INFO(name);
        CHECK_FALSE(dlsm::parse_frame_file_name(name).has_value());
    }
}

// ---------------------------------------------------------------------------------------------
// Round trips

TEST_CASE("frame round trip with every field is bit-exact", "[result_files]") {
    TempDir dir("results");
    const FrameData f = full_frame(9);
    const fs::path path = dir.path / dlsm::frame_file_name(f.frame, f.rank);
    dlsm::write_frame_h5(path, f); // creates frames/
    check_same(f, dlsm::read_frame_h5(path));
    CHECK(files_under(dir.path) == std::vector<std::string>{"frames/frame_000012.rank_0003.h5"});
}

TEST_CASE("frame round trip with some fields", "[result_files]") {
    TempDir dir("results");
    FrameData f = full_frame(5);
    SECTION("displacement only") {
        f.velocity.clear();
        f.strain.clear();
        f.damage.clear();
        f.broken_bonds.clear();
    }
    SECTION("damage only") {
        f.displacement.clear();
        f.velocity.clear();
        f.strain.clear();
    }
    SECTION("ids only") {
        f.displacement.clear();
        f.velocity.clear();
        f.strain.clear();
        f.damage.clear();
        f.broken_bonds.clear();
    }
    const fs::path path = dir.path / "f.h5";
    dlsm::write_frame_h5(path, f);
    check_same(f, dlsm::read_frame_h5(path));
}

TEST_CASE("frame of a rank without particles", "[result_files]") {
    TempDir dir("results");
    FrameData f;
    f.rank = 1;
    f.nranks = 2;
    f.time = 2.5;
    const fs::path path = dir.path / "f.h5";
    dlsm::write_frame_h5(path, f);
    check_same(f, dlsm::read_frame_h5(path));
}

TEST_CASE("large frame round trips (chunked datasets)", "[result_files]") {
    TempDir dir("results");
    const FrameData f = full_frame(120000);
    const fs::path path = dir.path / "f.h5";
    dlsm::write_frame_h5(path, f);
    check_same(f, dlsm::read_frame_h5(path));
}

TEST_CASE("strain computed row by row is written chunk by chunk, the same file", "[result_files]") {
    TempDir dir("results");
    const FrameData f = full_frame(150000); // three chunks of rows
    dlsm::FrameView v = dlsm::view_of(f);
    v.strain = {};
    std::vector<std::pair<std::size_t, std::size_t>> calls; // (first, count)
    v.strain_rows = [&](std::size_t first, std::span<dlsm::Sym6> out) {
        calls.emplace_back(first, out.size());
        std::copy_n(f.strain.begin() + std::ptrdiff_t(first), out.size(), out.begin());
    };
    const fs::path path = dir.path / "f.h5";
    dlsm::write_frame_h5(path, v);
    check_same(f, dlsm::read_frame_h5(path));
    // every row asked for exactly once, in order, never the whole field at once
    REQUIRE(calls.size() >= 2);
    std::size_t next = 0;
    for (const auto& [first, count] : calls) {
        CHECK(first == next);
        CHECK(count < f.size());
        next = first + count;
    }
    CHECK(next == f.size());

    SECTION("not both rows and a row function") {
        v.strain = f.strain;
        const fs::path other = dir.path / "g.h5";
        CHECK_THAT(error_of([&] { dlsm::write_frame_h5(other, v); }, ErrorCode::Internal),
                   Contains("strain is given both as rows and as a row function"));
        CHECK_FALSE(fs::exists(other));
    }
}

TEST_CASE("damage computed row by row is written chunk by chunk, the same file", "[result_files]") {
    TempDir dir("results");
    const FrameData f = full_frame(150000); // three chunks of rows
    dlsm::FrameView v = dlsm::view_of(f);
    v.damage = {};
    v.broken_bonds = {};
    std::vector<std::pair<std::size_t, std::size_t>> calls; // (first, count)
    v.damage_rows = [&](std::size_t first, std::span<float> damage,
                        std::span<std::int32_t> broken) {
        REQUIRE(damage.size() == broken.size());
        calls.emplace_back(first, damage.size());
        std::copy_n(f.damage.begin() + std::ptrdiff_t(first), damage.size(), damage.begin());
        std::copy_n(f.broken_bonds.begin() + std::ptrdiff_t(first), broken.size(), broken.begin());
    };
    const fs::path path = dir.path / "f.h5";
    dlsm::write_frame_h5(path, v);
    check_same(f, dlsm::read_frame_h5(path));
    // rows asked for in order, a chunk at a time, once per dataset (damage, then broken_bonds)
    REQUIRE(calls.size() >= 4);
    std::size_t next = 0, passes = 0;
    for (const auto& [first, count] : calls) {
        if (first == 0 && next != 0) {
            CHECK(next == f.size());
            next = 0;
        }
        passes += first == 0;
        CHECK(first == next);
        CHECK(count < f.size());
        next = first + count;
    }
    CHECK(next == f.size());
    CHECK(passes == 2);

    SECTION("not both rows and a row function") {
        v.damage = f.damage;
        v.broken_bonds = f.broken_bonds;
        const fs::path other = dir.path / "g.h5";
        CHECK_THAT(error_of([&] { dlsm::write_frame_h5(other, v); }, ErrorCode::Internal),
                   Contains("damage is given both as rows and as a row function"));
        CHECK_FALSE(fs::exists(other));
    }
    SECTION("rows outside [0, 1] or negative counts are refused, and nothing is left") {
        const bool bad_damage = GENERATE(true, false);
        v.damage_rows = [&](std::size_t first, std::span<float> damage,
                            std::span<std::int32_t> broken) {
            for (std::size_t k = 0; k < damage.size(); ++k) {
                damage[k] = 0.5f;
                broken[k] = 1;
                if (first + k != 140000)
                    continue;
                if (bad_damage)
                    damage[k] = 1.5f;
                else
                    broken[k] = -2;
            }
        };
        const fs::path other = dir.path / "h.h5";
        CHECK_THAT(error_of([&] { dlsm::write_frame_h5(other, v); }, ErrorCode::Internal),
                   Contains(bad_damage ? "damage[140000] = 1.5" : "broken_bonds[140000] = -2"));
        CHECK_FALSE(fs::exists(other));
        CHECK(files_under(dir.path) == std::vector<std::string>{"f.h5"});
    }
}

// ---------------------------------------------------------------------------------------------
// Writer checks

TEST_CASE("frame writer refuses inconsistent data and writes nothing", "[result_files]") {
    TempDir dir("results");
    FrameData f = full_frame(4);
    std::string expected;
    SECTION("array of another length") {
        f.velocity.pop_back();
        expected = "velocity has 3 entries, id has 4";
    }
    SECTION("strain of another length") {
        f.strain.push_back({});
        expected = "strain has 5 entries";
    }
    SECTION("ids not ascending") {
        f.id[2] = f.id[1];
        expected = "not strictly ascending";
    }
    SECTION("ids descending") {
        std::swap(f.id[0], f.id[3]);
        expected = "not strictly ascending";
    }
    SECTION("damage without broken_bonds") {
        f.broken_bonds.clear();
        expected = "damage and broken_bonds";
    }
    SECTION("damage outside [0, 1]") {
        f.damage[1] = 1.5f;
        expected = "damage[1]";
    }
    SECTION("rank outside nranks") {
        f.rank = 4;
        expected = "rank = 4";
    }
    const fs::path path = dir.path / dlsm::frame_file_name(12, 3);
    CHECK_THAT(error_of([&] { dlsm::write_frame_h5(path, f); }, ErrorCode::Internal),
               Contains(expected));
    CHECK_FALSE(fs::exists(path));
    CHECK(files_under(dir.path).empty());
}

TEST_CASE("frame writer never leaves a .tmp file behind", "[result_files]") {
    TempDir dir("results");
    SECTION("after success") {
        for (int frame = 0; frame < 3; ++frame) {
            dlsm::write_frame_h5(dir.path / dlsm::frame_file_name(frame, 0), full_frame(3));
        }
        dlsm::write_frame_h5(dir.path / dlsm::frame_file_name(1, 0), full_frame(2)); // replace
        const std::vector<std::string> files = files_under(dir.path);
        CHECK(files == std::vector<std::string>{"frames/frame_000000.rank_0000.h5",
                                                "frames/frame_000001.rank_0000.h5",
                                                "frames/frame_000002.rank_0000.h5"});
        for (const std::string& name : files)
            CHECK(dlsm::parse_frame_file_name(name));
        CHECK(dlsm::read_frame_h5(dir.path / dlsm::frame_file_name(1, 0)).size() == 2);
    }
    SECTION("after a failed rename") {
        const fs::path path = dir.path / dlsm::frame_file_name(0, 0);
        fs::create_directories(path / "occupied"); // a non-empty folder cannot be replaced
        error_of([&] { dlsm::write_frame_h5(path, full_frame(3)); }, ErrorCode::Io);
        CHECK_FALSE(fs::exists(path.string() + ".tmp"));
        CHECK(fs::is_directory(path / "occupied"));
    }
}

TEST_CASE("a .tmp frame name is never taken for a frame", "[result_files]") {
    const std::string name = dlsm::frame_file_name(5, 1).string();
    CHECK(dlsm::parse_frame_file_name(name));
    CHECK_FALSE(dlsm::parse_frame_file_name(name + ".tmp"));
}

// ---------------------------------------------------------------------------------------------
// Reader: one test per class of bad file

TEST_CASE("frame reader: a text file is not an HDF5 file", "[result_files]") {
    TempDir dir("results");
    const fs::path path = dir.path / "frame_000000.rank_0000.h5";
    std::ofstream(path) << "not hdf5\n";
    CHECK_THAT(error_of([&] { dlsm::read_frame_h5(path); }, ErrorCode::InvalidResult),
               Contains(path.string() + ": is not an HDF5 file"));
}

TEST_CASE("frame reader: missing file", "[result_files]") {
    TempDir dir("results");
    const fs::path path = dir.path / "none.h5";
    CHECK_THAT(error_of([&] { dlsm::read_frame_h5(path); }, ErrorCode::Io),
               Contains(path.string()));
}

TEST_CASE("frame reader: wrong format attribute (a particles file)", "[result_files]") {
    TempDir dir("results");
    const fs::path path = dir.path / "particles.h5";
    dlsm::write_particles_h5(path, dlsm::ModelData{});
    CHECK_THAT(error_of([&] { dlsm::read_frame_h5(path); }, ErrorCode::InvalidResult),
               Contains("not a dlsm frame file") && Contains("dlsm-particles"));
}

TEST_CASE("frame reader: newer version", "[result_files]") {
    TempDir dir("results");
    const fs::path path = written_frame(dir);
    RawFile(path).int_attribute("version", 7);
    CHECK_THAT(error_of([&] { dlsm::read_frame_h5(path); }, ErrorCode::InvalidResult),
               Contains("version 7") && Contains("supported version 1"));
}

TEST_CASE("frame reader: missing dataset or attribute", "[result_files]") {
    TempDir dir("results");
    const fs::path path = written_frame(dir);
    SECTION("id") {
        RawFile(path).remove("/id");
        CHECK_THAT(error_of([&] { dlsm::read_frame_h5(path); }, ErrorCode::InvalidResult),
                   Contains("missing dataset /id"));
    }
    SECTION("broken_bonds without damage") {
        RawFile(path).remove("/damage");
        CHECK_THAT(error_of([&] { dlsm::read_frame_h5(path); }, ErrorCode::InvalidResult),
                   Contains("/broken_bonds is present without dataset /damage"));
    }
    SECTION("damage without broken_bonds") {
        RawFile(path).remove("/broken_bonds");
        CHECK_THAT(error_of([&] { dlsm::read_frame_h5(path); }, ErrorCode::InvalidResult),
                   Contains("/damage is present without dataset /broken_bonds"));
    }
    SECTION("step attribute") {
        {
            RawFile f(path);
            REQUIRE(H5Adelete(f.id, "step") >= 0);
        }
        CHECK_THAT(error_of([&] { dlsm::read_frame_h5(path); }, ErrorCode::InvalidResult),
                   Contains("missing attribute \"step\""));
    }
}

TEST_CASE("frame reader: wrong shape", "[result_files]") {
    TempDir dir("results");
    const fs::path path = written_frame(dir, 4);
    {
        RawFile f(path);
        f.remove("/strain");
        f.dataset("/strain", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, {4, 3},
                  std::vector<double>(12, 0.0));
    }
    CHECK_THAT(error_of([&] { dlsm::read_frame_h5(path); }, ErrorCode::InvalidResult),
               Contains(path.string() + ": dataset /strain has shape [4, 3], expected [4, 6]"));
}

TEST_CASE("frame reader: wrong class (float ids)", "[result_files]") {
    TempDir dir("results");
    const fs::path path = written_frame(dir, 4);
    {
        RawFile f(path);
        f.remove("/id");
        f.dataset("/id", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, {4}, std::vector<double>{1, 2, 3, 4});
    }
    CHECK_THAT(error_of([&] { dlsm::read_frame_h5(path); }, ErrorCode::InvalidResult),
               Contains("dataset /id has class float, expected integer"));
}

TEST_CASE("frame reader: wrong attribute class", "[result_files]") {
    TempDir dir("results");
    const fs::path path = written_frame(dir, 4);
    RawFile(path).int_attribute("time", 3);
    CHECK_THAT(error_of([&] { dlsm::read_frame_h5(path); }, ErrorCode::InvalidResult),
               Contains("attribute \"time\" of / has class integer, expected float"));
}

TEST_CASE("frame reader: length mismatch", "[result_files]") {
    TempDir dir("results");
    const fs::path path = written_frame(dir, 4);
    {
        RawFile f(path);
        f.remove("/velocity");
        f.dataset("/velocity", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, {3, 3},
                  std::vector<double>(9, 0.0));
    }
    CHECK_THAT(error_of([&] { dlsm::read_frame_h5(path); }, ErrorCode::InvalidResult),
               Contains("dataset /velocity has shape [3, 3], expected [4, 3] (the length of /id)"));
}

TEST_CASE("frame reader: ids not ascending", "[result_files]") {
    TempDir dir("results");
    const fs::path path = written_frame(dir, 4);
    {
        RawFile f(path);
        f.remove("/id");
        f.dataset("/id", H5T_STD_I64LE, H5T_NATIVE_INT64, {4},
                  std::vector<std::int64_t>{1, 5, 5, 9});
    }
    CHECK_THAT(error_of([&] { dlsm::read_frame_h5(path); }, ErrorCode::InvalidResult),
               Contains("dataset /id is not strictly ascending") && Contains("/id[2] = 5"));
}

TEST_CASE("frame reader: inconsistent rank attributes", "[result_files]") {
    TempDir dir("results");
    const fs::path path = written_frame(dir, 4);
    RawFile(path).int_attribute("rank", 4); // nranks = 4
    CHECK_THAT(error_of([&] { dlsm::read_frame_h5(path); }, ErrorCode::InvalidResult),
               Contains("attribute \"rank\" of / = 4 is not in [0, 4)"));
}

TEST_CASE("frame reader: damage outside [0, 1]", "[result_files]") {
    TempDir dir("results");
    const fs::path path = written_frame(dir, 4);
    {
        RawFile f(path);
        f.remove("/damage");
        f.dataset("/damage", H5T_IEEE_F32LE, H5T_NATIVE_FLOAT, {4},
                  std::vector<float>{0, 0.5f, -1, 1});
    }
    CHECK_THAT(error_of([&] { dlsm::read_frame_h5(path); }, ErrorCode::InvalidResult),
               Contains("dataset /damage[2]"));
}

// ---------------------------------------------------------------------------------------------
// write_file_atomic

TEST_CASE("write_file_atomic writes and replaces a file", "[result_files]") {
    TempDir dir("results");
    const fs::path path = dir.path / "model.json";
    dlsm::write_file_atomic(path, "first");
    dlsm::write_file_atomic(path, std::string("sec\0ond\n", 8));
    std::ifstream in(path, std::ios::binary);
    std::stringstream contents;
    contents << in.rdbuf();
    CHECK(contents.str() == std::string("sec\0ond\n", 8));
    CHECK(files_under(dir.path) == std::vector<std::string>{"model.json"});
}

TEST_CASE("write_file_atomic: empty contents", "[result_files]") {
    TempDir dir("results");
    const fs::path path = dir.path / "empty.txt";
    dlsm::write_file_atomic(path, "");
    CHECK(fs::exists(path));
    CHECK(fs::file_size(path) == 0);
}

TEST_CASE("write_file_atomic: failures are I/O errors and leave no temp file", "[result_files]") {
    TempDir dir("results");
    SECTION("missing folder") {
        const fs::path path = dir.path / "missing" / "a.txt";
        CHECK_THAT(error_of([&] { dlsm::write_file_atomic(path, "x"); }, ErrorCode::Io),
                   Contains(path.string()));
    }
    SECTION("target is a non-empty folder") {
        const fs::path path = dir.path / "a.txt";
        fs::create_directories(path / "x");
        CHECK_THAT(error_of([&] { dlsm::write_file_atomic(path, "x"); }, ErrorCode::Io),
                   Contains(path.string()));
        CHECK_FALSE(fs::exists(path.string() + ".tmp"));
    }
}
