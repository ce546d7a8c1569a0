// particles.h5: round trips, chunked storage, and one test per class of bad file.
#include <hdf5.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <string>
#include <vector>

#include <catch2/catch.hpp>

#include "../support/expect_error.hpp"
#include "../support/same_bits.hpp"
#include "../support/temp_dir.hpp"
#include "dlsm/common/error.hpp"
#include "dlsm/common/model_data.hpp"
#include "dlsm/common/result_files.hpp"

namespace fs = std::filesystem;
using Catch::Matchers::Contains;
using dlsm::Error;
using dlsm::ErrorCode;

namespace {

// A fresh folder per test, removed afterwards.
// The message of the dlsm::Error `f` throws, after checking its code.
using ::same_bits; // the arrays' overload (support/same_bits.hpp), beside the model's

bool same_bits(const dlsm::ModelData& a, const dlsm::ModelData& b) {
    return same_bits(a.particles.id, b.particles.id) &&
           same_bits(a.particles.position, b.particles.position) &&
           same_bits(a.particles.volume, b.particles.volume) &&
           same_bits(a.particles.radius, b.particles.radius) &&
           same_bits(a.particles.material, b.particles.material) &&
           same_bits(a.bonds.pairs, b.bonds.pairs) && same_bits(a.bonds.material, b.bonds.material);
}

// A chain of n particles (ids 10, 20, ...; not in id order) bonded to their neighbours.
dlsm::ModelData chain(std::size_t n) {
    dlsm::ModelData d;
    for (std::size_t k = 0; k < n; ++k) {
        const double x = static_cast<double>(k);
        d.particles.id.push_back(static_cast<std::int64_t>((n - k) * 10));
        d.particles.position.push_back({x * 0.1, 1.0 / 3.0 + x, -x * 1e-300});
        d.particles.volume.push_back(1e-3 + x * 1e-9);
        d.particles.radius.push_back(0.05);
        d.particles.material.push_back(static_cast<std::int32_t>(k % 2));
    }
    for (std::size_t k = 0; k + 1 < n; ++k) {
        d.bonds.pairs.push_back(
            {static_cast<std::int64_t>((n - k - 1) * 10), static_cast<std::int64_t>((n - k) * 10)});
        d.bonds.material.push_back(static_cast<std::int32_t>(k % 3));
    }
    return d;
}

// Raw HDF5 edits of a file written by write_particles_h5, to make it bad in one way.
struct RawFile {
    hid_t id;
    explicit RawFile(const fs::path& path) : id(H5Fopen(path.c_str(), H5F_ACC_RDWR, H5P_DEFAULT)) {
        REQUIRE(id >= 0);
    }
    ~RawFile() { H5Fclose(id); }

    void remove(const char* name) { REQUIRE(H5Ldelete(id, name, H5P_DEFAULT) >= 0); }

    void dataset(const char* name, hid_t type, std::vector<hsize_t> dims) {
        const hid_t space = H5Screate_simple(static_cast<int>(dims.size()), dims.data(), nullptr);
        const hid_t ds = H5Dcreate2(id, name, type, space, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
        REQUIRE(ds >= 0);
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

    void string_attribute(const char* name, const std::string& value) {
        if (H5Aexists(id, name) > 0)
            REQUIRE(H5Adelete(id, name) >= 0);
        const hid_t type = H5Tcopy(H5T_C_S1);
        H5Tset_size(type, value.size() + 1);
        const hid_t space = H5Screate(H5S_SCALAR);
        const hid_t a = H5Acreate2(id, name, type, space, H5P_DEFAULT, H5P_DEFAULT);
        REQUIRE(H5Awrite(a, type, value.c_str()) >= 0);
        H5Aclose(a);
        H5Sclose(space);
        H5Tclose(type);
    }
};

// Layout and filters of one dataset of a file.
struct Storage {
    H5D_layout_t layout = H5D_LAYOUT_ERROR;
    std::vector<hsize_t> chunk;
    std::vector<H5Z_filter_t> filters;
};

Storage storage_of(const fs::path& path, const char* dataset) {
    Storage s;
    const hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
    const hid_t ds = H5Dopen2(f, dataset, H5P_DEFAULT);
    const hid_t dcpl = H5Dget_create_plist(ds);
    s.layout = H5Pget_layout(dcpl);
    if (s.layout == H5D_CHUNKED) {
        s.chunk.resize(2);
        s.chunk.resize(static_cast<std::size_t>(H5Pget_chunk(dcpl, 2, s.chunk.data())));
        const int n = H5Pget_nfilters(dcpl);
        for (int k = 0; k < n; ++k) {
            unsigned flags = 0, config = 0;
            std::size_t nvalues = 0;
            s.filters.push_back(H5Pget_filter2(dcpl, static_cast<unsigned>(k), &flags, &nvalues,
                                               nullptr, 0, nullptr, &config));
        }
    }
    H5Pclose(dcpl);
    H5Dclose(ds);
    H5Fclose(f);
    return s;
}

} // namespace

TEST_CASE("particles.h5 round trip is bit-exact", "[particles_h5]") {
    TempDir dir("particles");
    dlsm::ModelData d = chain(7);
    d.particles.position[2] = {-0.0, std::numeric_limits<double>::denorm_min(),
                               std::numeric_limits<double>::max()};
    d.particles.volume[3] = std::nextafter(1.0, 2.0);
    d.particles.id[4] = std::numeric_limits<std::int64_t>::max();
    d.particles.material[5] = std::numeric_limits<std::int32_t>::min();
    const fs::path path = dir.path / "particles.h5";
    dlsm::write_particles_h5(path, d);
    const dlsm::ModelData back = dlsm::read_particles_h5(path);
    CHECK(same_bits(d, back));
    CHECK(std::signbit(back.particles.position[2][0]));
    CHECK_FALSE(fs::exists(dir.path / "particles.h5.tmp"));
}

TEST_CASE("particles.h5 without bonds (M = 0) round trips", "[particles_h5]") {
    TempDir dir("particles");
    dlsm::ModelData d = chain(3);
    d.bonds = {};
    const fs::path path = dir.path / "particles.h5";
    dlsm::write_particles_h5(path, d);
    const dlsm::ModelData back = dlsm::read_particles_h5(path);
    CHECK(same_bits(d, back));
    CHECK(back.bonds.size() == 0);
    CHECK(back.particles.size() == 3);
}

TEST_CASE("particles.h5 without particles (N = 0) round trips", "[particles_h5]") {
    TempDir dir("particles");
    const fs::path path = dir.path / "particles.h5";
    dlsm::write_particles_h5(path, dlsm::ModelData{});
    const dlsm::ModelData back = dlsm::read_particles_h5(path);
    CHECK(back.particles.size() == 0);
    CHECK(back.particles.position.empty());
    CHECK(back.bonds.size() == 0);
}

TEST_CASE("particles.h5 with 200,000 particles is chunked and compressed", "[particles_h5]") {
    TempDir dir("particles");
    const dlsm::ModelData d = chain(200000);
    const fs::path path = dir.path / "particles.h5";
    dlsm::write_particles_h5(path, d);
    CHECK(same_bits(d, dlsm::read_particles_h5(path)));

    const Storage position = storage_of(path, "/particles/position");
    REQUIRE(position.layout == H5D_CHUNKED);
    REQUIRE(position.chunk.size() == 2);
    CHECK(position.chunk[1] == 3);
    CHECK(position.chunk[0] * 3 * sizeof(double) <= (1u << 20));
    CHECK(position.chunk[0] * 3 * sizeof(double) > (1u << 20) - 3 * sizeof(double));
    CHECK(position.filters == std::vector<H5Z_filter_t>{H5Z_FILTER_SHUFFLE, H5Z_FILTER_DEFLATE});

    const Storage pairs = storage_of(path, "/bonds/pairs");
    REQUIRE(pairs.layout == H5D_CHUNKED);
    CHECK(pairs.chunk == std::vector<hsize_t>{65536, 2});
}

TEST_CASE("particles.h5 chunks never have more rows than the dataset", "[particles_h5]") {
    TempDir dir("particles");
    const dlsm::ModelData d = chain(5000); // 120 kB of positions: chunked, in one chunk
    const fs::path path = dir.path / "particles.h5";
    dlsm::write_particles_h5(path, d);
    CHECK(same_bits(d, dlsm::read_particles_h5(path)));
    const Storage position = storage_of(path, "/particles/position");
    REQUIRE(position.layout == H5D_CHUNKED);
    CHECK(position.chunk == std::vector<hsize_t>{5000, 3});
    // Small datasets stay contiguous.
    CHECK(storage_of(path, "/particles/material").layout == H5D_CONTIGUOUS);
}

TEST_CASE("particles.h5 writer replaces an existing file", "[particles_h5]") {
    TempDir dir("particles");
    const fs::path path = dir.path / "particles.h5";
    dlsm::write_particles_h5(path, chain(5));
    dlsm::write_particles_h5(path, chain(2));
    CHECK(dlsm::read_particles_h5(path).particles.size() == 2);
    CHECK_FALSE(fs::exists(dir.path / "particles.h5.tmp"));
}

TEST_CASE("particles.h5 writer refuses arrays of different lengths", "[particles_h5]") {
    TempDir dir("particles");
    dlsm::ModelData d = chain(4);
    d.particles.radius.pop_back();
    const fs::path path = dir.path / "particles.h5";
    const std::string message =
        error_of([&] { dlsm::write_particles_h5(path, d); }, ErrorCode::Internal);
    CHECK_THAT(message, Contains("/particles/radius"));
    CHECK_FALSE(fs::exists(path));
    CHECK_FALSE(fs::exists(dir.path / "particles.h5.tmp"));
}

TEST_CASE("particles.h5 writer leaves no temp file when the rename fails", "[particles_h5]") {
    TempDir dir("particles");
    const fs::path path = dir.path / "particles.h5";
    fs::create_directories(path / "occupied"); // a non-empty folder cannot be replaced
    error_of([&] { dlsm::write_particles_h5(path, chain(3)); }, ErrorCode::Io);
    CHECK_FALSE(fs::exists(dir.path / "particles.h5.tmp"));
    CHECK(fs::is_directory(path));
}

TEST_CASE("particles.h5 reader: missing file is an I/O error naming it", "[particles_h5]") {
    TempDir dir("particles");
    const fs::path path = dir.path / "nothing.h5";
    CHECK_THAT(error_of([&] { dlsm::read_particles_h5(path); }, ErrorCode::Io),
               Contains(path.string()));
}

TEST_CASE("particles.h5 reader: a text file is not an HDF5 file", "[particles_h5]") {
    TempDir dir("particles");
    const fs::path path = dir.path / "particles.h5";
    std::ofstream(path) << "id,x,y,z\n0,0,0,0\n";
    const std::string message =
        error_of([&] { dlsm::read_particles_h5(path); }, ErrorCode::InvalidModel);
    CHECK_THAT(message, Contains(path.string()) && Contains("is not an HDF5 file"));
    CHECK_THAT(message, !Contains("HDF5-DIAG"));
}

TEST_CASE("particles.h5 reader: wrong format attribute", "[particles_h5]") {
    TempDir dir("particles");
    const fs::path path = dir.path / "particles.h5";
    dlsm::write_particles_h5(path, chain(3));
    RawFile(path).string_attribute("format", "dlsm-frame");
    const std::string message =
        error_of([&] { dlsm::read_particles_h5(path); }, ErrorCode::InvalidModel);
    CHECK_THAT(message, Contains("not a dlsm particles file") && Contains("dlsm-frame"));
}

TEST_CASE("particles.h5 reader: no format attribute", "[particles_h5]") {
    TempDir dir("particles");
    const fs::path path = dir.path / "particles.h5";
    dlsm::write_particles_h5(path, chain(3));
    {
        RawFile f(path);
        REQUIRE(H5Adelete(f.id, "format") >= 0);
    }
    CHECK_THAT(error_of([&] { dlsm::read_particles_h5(path); }, ErrorCode::InvalidModel),
               Contains("not a dlsm particles file") && Contains("format"));
}

TEST_CASE("particles.h5 reader: a frame file is not a particles file", "[particles_h5]") {
    TempDir dir("particles");
    const fs::path path = dir.path / "frame.h5";
    dlsm::FrameData f;
    f.id = {1, 2};
    dlsm::write_frame_h5(path, f);
    CHECK_THAT(error_of([&] { dlsm::read_particles_h5(path); }, ErrorCode::InvalidModel),
               Contains("not a dlsm particles file"));
}

TEST_CASE("particles.h5 reader: newer version", "[particles_h5]") {
    TempDir dir("particles");
    const fs::path path = dir.path / "particles.h5";
    dlsm::write_particles_h5(path, chain(3));
    RawFile(path).int_attribute("version", dlsm::kParticlesFormatVersion + 1);
    const std::string message =
        error_of([&] { dlsm::read_particles_h5(path); }, ErrorCode::InvalidModel);
    CHECK_THAT(message, Contains("version 2") && Contains("supported version 1"));
}

TEST_CASE("particles.h5 reader: missing dataset", "[particles_h5]") {
    TempDir dir("particles");
    const fs::path path = dir.path / "particles.h5";
    dlsm::write_particles_h5(path, chain(3));
    SECTION("particles") {
        RawFile(path).remove("/particles/volume");
        CHECK_THAT(error_of([&] { dlsm::read_particles_h5(path); }, ErrorCode::InvalidModel),
                   Contains(path.string()) && Contains("missing dataset /particles/volume"));
    }
    SECTION("bonds") {
        RawFile(path).remove("/bonds/material");
        CHECK_THAT(error_of([&] { dlsm::read_particles_h5(path); }, ErrorCode::InvalidModel),
                   Contains("missing dataset /bonds/material"));
    }
    SECTION("group") {
        RawFile(path).remove("/bonds");
        CHECK_THAT(error_of([&] { dlsm::read_particles_h5(path); }, ErrorCode::InvalidModel),
                   Contains("missing group /bonds"));
    }
}

TEST_CASE("particles.h5 reader: wrong shape", "[particles_h5]") {
    TempDir dir("particles");
    const fs::path path = dir.path / "particles.h5";
    dlsm::write_particles_h5(path, chain(10));
    SECTION("second dimension") {
        RawFile f(path);
        f.remove("/particles/position");
        f.dataset("/particles/position", H5T_IEEE_F64LE, {10, 2});
    }
    SECTION("rank") {
        RawFile f(path);
        f.remove("/particles/position");
        f.dataset("/particles/position", H5T_IEEE_F64LE, {30});
    }
    const std::string message =
        error_of([&] { dlsm::read_particles_h5(path); }, ErrorCode::InvalidModel);
    CHECK_THAT(message, Contains(path.string() + ": dataset /particles/position has shape"));
    CHECK_THAT(message, Contains("expected [10, 3]"));
}

TEST_CASE("particles.h5 reader: wrong shape of bond pairs", "[particles_h5]") {
    TempDir dir("particles");
    const fs::path path = dir.path / "particles.h5";
    dlsm::write_particles_h5(path, chain(10));
    {
        RawFile f(path);
        f.remove("/bonds/pairs");
        f.dataset("/bonds/pairs", H5T_STD_I64LE, {9, 3});
    }
    CHECK_THAT(error_of([&] { dlsm::read_particles_h5(path); }, ErrorCode::InvalidModel),
               Contains("dataset /bonds/pairs has shape [9, 3], expected [9, 2]"));
}

TEST_CASE("particles.h5 reader: wrong class (float ids)", "[particles_h5]") {
    TempDir dir("particles");
    const fs::path path = dir.path / "particles.h5";
    dlsm::write_particles_h5(path, chain(3));
    {
        RawFile f(path);
        f.remove("/particles/id");
        f.dataset("/particles/id", H5T_IEEE_F64LE, {3});
    }
    CHECK_THAT(error_of([&] { dlsm::read_particles_h5(path); }, ErrorCode::InvalidModel),
               Contains("dataset /particles/id has class float, expected integer"));
}

TEST_CASE("particles.h5 reader: wrong class (integer positions)", "[particles_h5]") {
    TempDir dir("particles");
    const fs::path path = dir.path / "particles.h5";
    dlsm::write_particles_h5(path, chain(3));
    {
        RawFile f(path);
        f.remove("/particles/position");
        f.dataset("/particles/position", H5T_STD_I32LE, {3, 3});
    }
    CHECK_THAT(error_of([&] { dlsm::read_particles_h5(path); }, ErrorCode::InvalidModel),
               Contains("dataset /particles/position has class integer, expected float"));
}

TEST_CASE("particles.h5 reader: length mismatch in a group", "[particles_h5]") {
    TempDir dir("particles");
    const fs::path path = dir.path / "particles.h5";
    dlsm::write_particles_h5(path, chain(10));
    SECTION("particles") {
        {
            RawFile f(path);
            f.remove("/particles/radius");
            f.dataset("/particles/radius", H5T_IEEE_F64LE, {9});
        }
        CHECK_THAT(error_of([&] { dlsm::read_particles_h5(path); }, ErrorCode::InvalidModel),
                   Contains("dataset /particles/radius has shape [9], expected [10]") &&
                       Contains("/particles/id"));
    }
    SECTION("bonds") {
        {
            RawFile f(path);
            f.remove("/bonds/material");
            f.dataset("/bonds/material", H5T_STD_I32LE, {10});
        }
        CHECK_THAT(error_of([&] { dlsm::read_particles_h5(path); }, ErrorCode::InvalidModel),
                   Contains("dataset /bonds/material has shape [10], expected [9]") &&
                       Contains("/bonds/pairs"));
    }
}

TEST_CASE("particles.h5 reader: integers outside int32 are refused, not clipped",
          "[particles_h5]") {
    TempDir dir("particles");
    const fs::path path = dir.path / "particles.h5";
    dlsm::write_particles_h5(path, chain(3));
    {
        RawFile f(path);
        f.remove("/particles/material");
        const hsize_t n = 3;
        const hid_t space = H5Screate_simple(1, &n, nullptr);
        const hid_t ds = H5Dcreate2(f.id, "/particles/material", H5T_STD_I64LE, space, H5P_DEFAULT,
                                    H5P_DEFAULT, H5P_DEFAULT);
        const std::int64_t values[3] = {0, std::int64_t{1} << 40, 1};
        REQUIRE(H5Dwrite(ds, H5T_NATIVE_INT64, H5S_ALL, H5S_ALL, H5P_DEFAULT, values) >= 0);
        H5Dclose(ds);
        H5Sclose(space);
    }
    CHECK_THAT(error_of([&] { dlsm::read_particles_h5(path); }, ErrorCode::InvalidModel),
               Contains("dataset /particles/material holds values outside the range of int32"));
}

TEST_CASE("particles.h5 reader: a group where a dataset should be", "[particles_h5]") {
    TempDir dir("particles");
    const fs::path path = dir.path / "particles.h5";
    dlsm::write_particles_h5(path, chain(3));
    {
        RawFile f(path);
        f.remove("/particles/volume");
        const hid_t g =
            H5Gcreate2(f.id, "/particles/volume", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
        REQUIRE(g >= 0);
        H5Gclose(g);
    }
    CHECK_THAT(error_of([&] { dlsm::read_particles_h5(path); }, ErrorCode::InvalidModel),
               Contains("/particles/volume is not a dataset"));
}

// Found by tests/fuzz (fuzz_particles_h5): a file whose integer type claimed 4 GiB per element
// made HDF5 allocate conversion buffers of that size (out of memory) before any check. The
// reader refuses elements wider than 8 bytes before reading.
TEST_CASE("particles.h5 reader: elements wider than 8 bytes are refused before reading",
          "[particles_h5][fuzz]") {
    TempDir dir("particles");
    const fs::path path = dir.path / "particles.h5";
    dlsm::write_particles_h5(path, chain(3));
    {
        RawFile f(path);
        f.remove("/particles/id");
        const hid_t wide = H5Tcopy(H5T_STD_I64LE);
        REQUIRE(H5Tset_size(wide, std::size_t(1) << 20) >= 0);
        f.dataset("/particles/id", wide, {3});
        H5Tclose(wide);
    }
    CHECK_THAT(error_of([&] { dlsm::read_particles_h5(path); }, ErrorCode::InvalidModel),
               Contains("dataset /particles/id has elements of 1048576 bytes, expected int64"));
}
