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
#include "dlsm/base/error.hpp"
#include "dlsm/model/model_data.hpp"
#include "dlsm/results/result_files.hpp"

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

// ---------------------------------------------------------------------------------------------
// Nothing outside the file is read (issue 20, finding 1): a particles.h5 from the network
// must not make the daemon or the solver read another file, whatever HDF5 feature it uses.

namespace {

// A file of 3 float64 values standing for a secret the reader may read (a key, /etc/shadow).
fs::path secret_file(const fs::path& dir) {
    fs::path path = dir / "secret.bin";
    const double values[3] = {4242.4242, 4343.4343, 4444.4444};
    std::ofstream(path, std::ios::binary)
        .write(reinterpret_cast<const char*>(values), sizeof values);
    return path;
}

// Replaces /particles/volume (3 rows) with a float64 dataset made with `dcpl`.
void replace_volume(const fs::path& path, hid_t dcpl) {
    RawFile f(path);
    f.remove("/particles/volume");
    const hsize_t dims[1] = {3};
    const hid_t space = H5Screate_simple(1, dims, nullptr);
    const hid_t ds = H5Dcreate2(f.id, "/particles/volume", H5T_IEEE_F64LE, space, H5P_DEFAULT, dcpl,
                                H5P_DEFAULT);
    REQUIRE(ds >= 0);
    H5Dclose(ds);
    H5Sclose(space);
}

// A filter HDF5 does not implement (id 32000, as a plugin would register): passes data through.
std::size_t pass_through(unsigned, std::size_t, const unsigned[], std::size_t nbytes, std::size_t*,
                         void**) {
    return nbytes;
}

} // namespace

TEST_CASE("particles.h5 reader: data in an external raw file is refused, its bytes never shown",
          "[particles_h5][security]") {
    TempDir dir("particles");
    const fs::path path = dir.path / "particles.h5";
    dlsm::write_particles_h5(path, chain(3));
    const fs::path secret = secret_file(dir.path);
    const hid_t dcpl = H5Pcreate(H5P_DATASET_CREATE);
    REQUIRE(H5Pset_external(dcpl, secret.c_str(), 0, 3 * sizeof(double)) >= 0);
    replace_volume(path, dcpl);
    H5Pclose(dcpl);
    // The file is valid HDF5 that reads the secret: HDF5 itself would serve it.
    {
        const hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
        const hid_t ds = H5Dopen2(f, "/particles/volume", H5P_DEFAULT);
        double v[3] = {};
        REQUIRE(H5Dread(ds, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, v) >= 0);
        CHECK(v[0] == 4242.4242);
        H5Dclose(ds);
        H5Fclose(f);
    }
    const std::string message =
        error_of([&] { dlsm::read_particles_h5(path); }, ErrorCode::InvalidModel);
    CHECK_THAT(message, Contains("/particles/volume") && Contains("external file"));
    CHECK_THAT(message, !Contains("4242") && !Contains(secret.string()));
}

TEST_CASE("particles.h5 reader: a virtual dataset (VDS) is refused", "[particles_h5][security]") {
    TempDir dir("particles");
    const fs::path path = dir.path / "particles.h5";
    const fs::path other = dir.path / "other.h5";
    dlsm::write_particles_h5(path, chain(3));
    dlsm::write_particles_h5(other, chain(3));
    const hsize_t dims[1] = {3};
    const hid_t source = H5Screate_simple(1, dims, nullptr);
    const hid_t dcpl = H5Pcreate(H5P_DATASET_CREATE);
    REQUIRE(H5Pset_virtual(dcpl, source, other.c_str(), "/particles/volume", source) >= 0);
    replace_volume(path, dcpl);
    H5Pclose(dcpl);
    H5Sclose(source);
    CHECK_THAT(error_of([&] { dlsm::read_particles_h5(path); }, ErrorCode::InvalidModel),
               Contains("/particles/volume is a virtual dataset"));
}

TEST_CASE("particles.h5 reader: a filter HDF5 does not implement is refused",
          "[particles_h5][security]") {
    TempDir dir("particles");
    const fs::path path = dir.path / "particles.h5";
    dlsm::write_particles_h5(path, chain(3));
    const H5Z_filter_t id = 32000;
    const H5Z_class2_t filter{H5Z_CLASS_T_VERS, id,      1,       1,
                              "pass-through",   nullptr, nullptr, pass_through};
    REQUIRE(H5Zregister(&filter) >= 0);
    const hsize_t chunk[1] = {3};
    const hid_t dcpl = H5Pcreate(H5P_DATASET_CREATE);
    REQUIRE(H5Pset_chunk(dcpl, 1, chunk) >= 0);
    REQUIRE(H5Pset_filter(dcpl, id, H5Z_FLAG_MANDATORY, 0, nullptr) >= 0);
    replace_volume(path, dcpl);
    H5Pclose(dcpl);
    CHECK_THAT(error_of([&] { dlsm::read_particles_h5(path); }, ErrorCode::InvalidModel),
               Contains("/particles/volume uses filter 32000"));
    H5Zunregister(id);
}

TEST_CASE("particles.h5 reader: external links are refused, also behind a soft link",
          "[particles_h5][security]") {
    TempDir dir("particles");
    const fs::path path = dir.path / "particles.h5";
    const fs::path other = dir.path / "other.h5";
    dlsm::write_particles_h5(path, chain(3));
    dlsm::write_particles_h5(other, chain(3));
    SECTION("a dataset that is an external link") {
        RawFile f(path);
        f.remove("/particles/volume");
        REQUIRE(H5Lcreate_external(other.c_str(), "/particles/volume", f.id, "/particles/volume",
                                   H5P_DEFAULT, H5P_DEFAULT) >= 0);
    }
    SECTION("a group that is an external link") {
        RawFile f(path);
        f.remove("/bonds");
        REQUIRE(H5Lcreate_external(other.c_str(), "/bonds", f.id, "/bonds", H5P_DEFAULT,
                                   H5P_DEFAULT) >= 0);
    }
    SECTION("a soft link to an external link") {
        RawFile f(path);
        f.remove("/particles/volume");
        REQUIRE(H5Lcreate_external(other.c_str(), "/particles/volume", f.id, "/outside",
                                   H5P_DEFAULT, H5P_DEFAULT) >= 0);
        REQUIRE(H5Lcreate_soft("/outside", f.id, "/particles/volume", H5P_DEFAULT, H5P_DEFAULT) >=
                0);
    }
    SECTION("a soft link to a group behind an external link") {
        RawFile f(path);
        f.remove("/bonds");
        REQUIRE(H5Lcreate_external(other.c_str(), "/bonds", f.id, "/outside", H5P_DEFAULT,
                                   H5P_DEFAULT) >= 0);
        REQUIRE(H5Lcreate_soft("/outside", f.id, "/bonds", H5P_DEFAULT, H5P_DEFAULT) >= 0);
    }
    CHECK_THROWS_AS(dlsm::read_particles_h5(path), Error);
}

namespace {

// Peak resident set of this process since the last reset_peak_rss(), bytes (VmHWM). Not
// getrusage's ru_maxrss: that one never goes down, so an earlier test could hide a peak.
std::int64_t peak_rss_bytes() {
    std::ifstream in("/proc/self/status");
    for (std::string line; std::getline(in, line);) {
        if (line.rfind("VmHWM:", 0) == 0)
            return std::stoll(line.substr(6)) * 1024; // "VmHWM:   123456 kB"
    }
    FAIL("no VmHWM in /proc/self/status");
    return 0;
}

// Sets the peak resident set (VmHWM) back to the current one (Linux >= 4.0).
void reset_peak_rss() {
    std::ofstream out("/proc/self/clear_refs");
    out << "5";
    out.close();
    REQUIRE(out.good());
}

// Replaces `name` by a [rows] or [rows, cols] dataset chunked by `chunk_rows` with shuffle +
// deflate (as write_particles_h5 stores large datasets). With `written`, every chunk holds
// compressed zeros: the first is compressed by HDF5, the others are copies of its stored bytes
// (H5Dwrite_chunk: no need to deflate a GiB of zeros again). Else no chunk is written (they
// read as the fill value, 0).
void zero_dataset(RawFile& f, const char* name, hid_t type, hsize_t rows, hsize_t cols,
                  hsize_t chunk_rows, bool written) {
    REQUIRE(rows % chunk_rows == 0);
    f.remove(name);
    const int rank = cols == 0 ? 1 : 2;
    const hsize_t dims[2] = {rows, cols};
    const hsize_t chunk[2] = {chunk_rows, cols};
    const hid_t space = H5Screate_simple(rank, dims, nullptr);
    const hid_t dcpl = H5Pcreate(H5P_DATASET_CREATE);
    REQUIRE(H5Pset_chunk(dcpl, rank, chunk) >= 0);
    REQUIRE(H5Pset_shuffle(dcpl) >= 0);
    REQUIRE(H5Pset_deflate(dcpl, 4) >= 0);
    const hid_t ds = H5Dcreate2(f.id, name, type, space, H5P_DEFAULT, dcpl, H5P_DEFAULT);
    REQUIRE(ds >= 0);
    if (written) {
        const std::size_t width = cols == 0 ? 1 : cols;
        {
            const std::vector<char> zeros(chunk_rows * width * H5Tget_size(type), 0);
            const hsize_t start[2] = {0, 0};
            const hid_t file_space = H5Dget_space(ds);
            REQUIRE(H5Sselect_hyperslab(file_space, H5S_SELECT_SET, start, nullptr, chunk,
                                        nullptr) >= 0);
            const hid_t memory = H5Screate_simple(rank, chunk, nullptr);
            REQUIRE(H5Dwrite(ds, type, memory, file_space, H5P_DEFAULT, zeros.data()) >= 0);
            H5Sclose(memory);
            H5Sclose(file_space);
        }
        REQUIRE(H5Fflush(ds, H5F_SCOPE_LOCAL) >= 0);
        const hsize_t origin[2] = {0, 0};
        hsize_t stored = 0;
        REQUIRE(H5Dget_chunk_storage_size(ds, origin, &stored) >= 0);
        std::vector<char> raw(stored);
        std::uint32_t filters = 0;
        REQUIRE(H5Dread_chunk(ds, H5P_DEFAULT, origin, &filters, raw.data()) >= 0);
        for (hsize_t first = chunk_rows; first < rows; first += chunk_rows) {
            const hsize_t offset[2] = {first, 0};
            REQUIRE(H5Dwrite_chunk(ds, H5P_DEFAULT, filters, offset, raw.size(), raw.data()) >= 0);
        }
    }
    H5Dclose(ds);
    H5Pclose(dcpl);
    H5Sclose(space);
}

} // namespace

TEST_CASE("particles.h5 reader: a deflate bomb of 2^27 ids is refused before anything is "
          "allocated for it",
          "[particles_h5][limits]") {
    TempDir dir("particles");
    const fs::path path = dir.path / "particles.h5";
    dlsm::write_particles_h5(path, chain(3));
    const hsize_t n = hsize_t{1} << 27; // 1 GiB of int64 ids, 7 GiB of particle data in all
    {
        RawFile f(path);
        // The ids written: zeros deflate ~1000x, 1 GiB into about a MiB.
        zero_dataset(f, "/particles/id", H5T_STD_I64LE, n, 0, hsize_t{1} << 20, true);
        // The other columns declared as long, never written.
        zero_dataset(f, "/particles/position", H5T_IEEE_F64LE, n, 3, hsize_t{1} << 16, false);
        zero_dataset(f, "/particles/volume", H5T_IEEE_F64LE, n, 0, hsize_t{1} << 17, false);
        zero_dataset(f, "/particles/radius", H5T_IEEE_F64LE, n, 0, hsize_t{1} << 17, false);
        zero_dataset(f, "/particles/material", H5T_STD_I32LE, n, 0, hsize_t{1} << 18, false);
    }
    INFO("file size " << fs::file_size(path));
    REQUIRE(fs::file_size(path) < (std::uintmax_t{4} << 20));

    reset_peak_rss();
    const std::int64_t rss_before = peak_rss_bytes();
    const auto t0 = std::chrono::steady_clock::now();
    const std::string message =
        error_of([&] { dlsm::read_particles_h5(path); }, ErrorCode::InvalidModel);
    const double seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    const std::int64_t rss_growth = peak_rss_bytes() - rss_before;
    INFO(message);
    CHECK_THAT(message, Contains("particles.h5"));
    CHECK_THAT(message, Contains("dataset /particles/position, has shape [134217728, 3]"));
    CHECK_THAT(message, Contains("max_expansion"));
    CHECK_THAT(message, Contains("256 times"));
    CHECK(rss_growth < (std::int64_t{64} << 20)); // before the fix: > 1 GiB
    CHECK(seconds < 2.0);                         // shapes and chunk sizes only, no data

    // The same file is also refused by a lower particle limit, before the sizes are looked at.
    dlsm::ModelLimits low;
    low.max_particles = 1000;
    CHECK_THAT(error_of([&] { dlsm::read_particles_h5(path, low); }, ErrorCode::InvalidModel),
               Contains("dataset /particles/id declares 134217728 particles, more than the limit "
                        "of 1000 (max_particles)"));
}

TEST_CASE("particles.h5 reader: a bomb in one column with short others fails on the shapes "
          "without reading the bomb",
          "[particles_h5][limits]") {
    TempDir dir("particles");
    const fs::path path = dir.path / "particles.h5";
    dlsm::write_particles_h5(path, chain(3));
    {
        RawFile f(path);
        zero_dataset(f, "/particles/id", H5T_STD_I64LE, hsize_t{1} << 27, 0, hsize_t{1} << 20,
                     true);
    }
    reset_peak_rss();
    const std::int64_t rss_before = peak_rss_bytes();
    CHECK_THAT(error_of([&] { dlsm::read_particles_h5(path); }, ErrorCode::InvalidModel),
               Contains("dataset /particles/position has shape [3, 3], expected [134217728, 3]"));
    CHECK(peak_rss_bytes() - rss_before < (std::int64_t{64} << 20)); // before the fix: 1 GiB
}

TEST_CASE("particles.h5 reader: a model within the limits is read; lower limits refuse it",
          "[particles_h5][limits]") {
    TempDir dir("particles");
    const fs::path path = dir.path / "particles.h5";
    dlsm::write_particles_h5(path, chain(200000)); // 14 MB declared, chunked and compressed
    dlsm::ModelLimits limits;
    limits.max_particles = 200000;
    limits.max_bonds = 199999;
    CHECK(dlsm::read_particles_h5(path, limits).particles.size() == 200000);
    limits.max_bonds = 199998;
    CHECK_THAT(error_of([&] { dlsm::read_particles_h5(path, limits); }, ErrorCode::InvalidModel),
               Contains("dataset /bonds/pairs declares 199999 bonds, more than the limit of "
                        "199998 (max_bonds)"));
    limits.max_bonds = 199999;
    limits.free_bytes = 0;
    limits.max_expansion = 1.0; // compressed: stores less than it declares
    CHECK_THAT(error_of([&] { dlsm::read_particles_h5(path, limits); }, ErrorCode::InvalidModel),
               Contains("more than 1 times what they store"));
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
