// The Collector (merge_results) on synthetic results folders (sample_results.hpp), and the
// geometry files and run.json it reads.
#include <hdf5.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <span>
#include <sstream>
#include <string>
#include <vector>

#include <catch2/catch.hpp>
#include <nlohmann/json.hpp>

#include "../support/expect_error.hpp"
#include "../support/temp_dir.hpp"
#include "dlsm/base/error.hpp"
#include "dlsm/collector/collector.hpp"
#include "dlsm/results/result_files.hpp"
#include "sample_results.hpp"

namespace fs = std::filesystem;
namespace sample = dlsm::sample;
using Catch::Matchers::Contains;
using dlsm::Error;
using dlsm::ErrorCode;
using dlsm::Field;
using dlsm::MergeOptions;
using dlsm::MergeReport;

namespace {

std::string read_bytes(const fs::path& path) {
    std::ifstream in(path, std::ios::binary);
    std::ostringstream s;
    s << in.rdbuf();
    return s.str();
}

void write_bytes(const fs::path& path, const std::string& bytes) {
    std::ofstream out(path, std::ios::binary | std::ios::trunc);
    out << bytes;
}

// Every file under `dir` (relative path → bytes): to prove a failed merge changed nothing.
std::map<std::string, std::string> snapshot(const fs::path& dir) {
    std::map<std::string, std::string> out;
    for (const auto& entry : fs::recursive_directory_iterator(dir)) {
        const std::string rel = fs::relative(entry.path(), dir).string();
        out[rel] = entry.is_regular_file() ? read_bytes(entry.path()) : std::string("<dir>");
    }
    return out;
}

MergeOptions no_plots() {
    MergeOptions o;
    o.plots = false;
    return o;
}

// ---------------------------------------------------------------------------------------------
// Reading HDF5 files directly (not through dlsm), to check what a plain reader sees.

struct RawDataset {
    H5T_class_t cls = H5T_NO_CLASS;
    std::size_t element_size = 0;
    std::vector<hsize_t> dims;
    std::vector<unsigned char> bytes;
    int filters = 0;
};

herr_t collect_dataset(hid_t root, const char* name, const H5O_info_t* info, void* out) {
    if (info->type != H5O_TYPE_DATASET)
        return 0;
    RawDataset d;
    const hid_t dataset = H5Dopen2(root, name, H5P_DEFAULT);
    const hid_t type = H5Dget_type(dataset);
    const hid_t native = H5Tget_native_type(type, H5T_DIR_ASCEND);
    const hid_t space = H5Dget_space(dataset);
    const hid_t dcpl = H5Dget_create_plist(dataset);
    d.cls = H5Tget_class(type);
    d.element_size = H5Tget_size(native);
    d.dims.resize(static_cast<std::size_t>(H5Sget_simple_extent_ndims(space)));
    H5Sget_simple_extent_dims(space, d.dims.data(), nullptr);
    d.filters = H5Pget_nfilters(dcpl);
    std::size_t count = 1;
    for (hsize_t x : d.dims)
        count *= static_cast<std::size_t>(x);
    d.bytes.resize(count * d.element_size);
    if (count > 0)
        H5Dread(dataset, native, H5S_ALL, H5S_ALL, H5P_DEFAULT, d.bytes.data());
    H5Pclose(dcpl);
    H5Sclose(space);
    H5Tclose(native);
    H5Tclose(type);
    H5Dclose(dataset);
    (*static_cast<std::map<std::string, RawDataset>*>(out))[name] = std::move(d);
    return 0;
}

std::map<std::string, RawDataset> all_datasets(const fs::path& path) {
    std::map<std::string, RawDataset> out;
    const hid_t file = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
    REQUIRE(file >= 0);
    H5Ovisit(file, H5_INDEX_NAME, H5_ITER_INC, collect_dataset, &out);
    H5Fclose(file);
    return out;
}

template <class T> std::vector<T> values_of(const RawDataset& d) {
    REQUIRE(d.element_size == sizeof(T));
    std::vector<T> out(d.bytes.size() / sizeof(T));
    if (!out.empty())
        std::memcpy(out.data(), d.bytes.data(), d.bytes.size());
    return out;
}

// A numeric attribute (scalar or 1-D) of object `object` as doubles / int64s.
template <class T>
std::vector<T> attribute_of(const fs::path& path, const char* object, const char* name) {
    const hid_t file = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
    REQUIRE(file >= 0);
    const hid_t attr = H5Aopen_by_name(file, object, name, H5P_DEFAULT, H5P_DEFAULT);
    REQUIRE(attr >= 0);
    const hid_t space = H5Aget_space(attr);
    const hssize_t n = H5Sget_simple_extent_npoints(space);
    std::vector<T> out(static_cast<std::size_t>(n));
    const hid_t memory = std::is_floating_point_v<T> ? H5T_NATIVE_DOUBLE : H5T_NATIVE_INT64;
    if (n > 0)
        REQUIRE(H5Aread(attr, memory, out.data()) >= 0);
    H5Sclose(space);
    H5Aclose(attr);
    H5Fclose(file);
    return out;
}

std::string string_attribute_of(const fs::path& path, const char* name) {
    const hid_t file = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
    REQUIRE(file >= 0);
    const hid_t attr = H5Aopen_by_name(file, "/", name, H5P_DEFAULT, H5P_DEFAULT);
    REQUIRE(attr >= 0);
    const hid_t type = H5Tcopy(H5T_C_S1);
    H5Tset_size(type, H5T_VARIABLE);
    char* value = nullptr;
    REQUIRE(H5Aread(attr, type, &value) >= 0);
    std::string out = value != nullptr ? value : "";
    H5free_memory(value);
    H5Tclose(type);
    H5Aclose(attr);
    H5Fclose(file);
    return out;
}

std::vector<std::int64_t> sorted_ids(const sample::Spec& spec) {
    std::vector<std::int64_t> ids;
    for (const auto& p : sample::particles(spec))
        ids.push_back(p.id);
    std::sort(ids.begin(), ids.end());
    return ids;
}

std::size_t count_of(const std::string& text, const std::string& what) {
    std::size_t n = 0;
    for (std::size_t at = text.find(what); at != std::string::npos; at = text.find(what, at + 1))
        ++n;
    return n;
}

} // namespace

// ---------------------------------------------------------------------------------------------
// Geometry files and run.json

TEST_CASE("geometry file names", "[collector][result_files]") {
    CHECK(dlsm::geometry_file_name(3) == fs::path("frames/geometry.rank_0003.h5"));
    CHECK(dlsm::geometry_file_name(12345) == fs::path("frames/geometry.rank_12345.h5"));
    CHECK(dlsm::parse_geometry_file_name("frames/geometry.rank_0003.h5") == 3);
    CHECK(dlsm::parse_geometry_file_name("geometry.rank_12345.h5") == 12345);
    for (const char* bad :
         {"geometry.rank_0003.h5.tmp", "geometry.rank_003.h5", "geometry.rank_00003.h5",
          "geometry.rank_0003.h5x", "frame_000000.rank_0003.h5", "geometry.rank_-003.h5", ""}) {
        INFO(bad);
        CHECK_FALSE(dlsm::parse_geometry_file_name(bad));
    }
    CHECK_THROWS_AS(dlsm::geometry_file_name(-1), Error);
}

TEST_CASE("geometry round trip is bit-exact and checked", "[collector][result_files]") {
    TempDir tmp("collector");
    sample::Spec spec;
    spec.nranks = 3;
    const dlsm::GeometryData g = sample::geometry_data(spec, 1);
    const fs::path path = tmp.path / dlsm::geometry_file_name(1);
    dlsm::write_geometry_h5(path, g);
    CHECK_FALSE(fs::exists(path.string() + ".tmp"));
    const dlsm::GeometryData back = dlsm::read_geometry_h5(path);
    CHECK(back.rank == 1);
    CHECK(back.nranks == 3);
    CHECK(back.id == g.id);
    CHECK(back.position == g.position);
    CHECK(back.material == g.material);
    CHECK(back.volume == g.volume);
    CHECK(string_attribute_of(path, "format") == "dlsm-geometry");

    dlsm::GeometryData bad = g;
    bad.volume[2] = 0;
    CHECK_THAT(
        error_of([&] { dlsm::write_geometry_h5(tmp.path / "bad.h5", bad); }, ErrorCode::Internal),
        Contains("volume[2]"));
    bad = g;
    std::swap(bad.id[0], bad.id[1]);
    CHECK_THAT(
        error_of([&] { dlsm::write_geometry_h5(tmp.path / "bad.h5", bad); }, ErrorCode::Internal),
        Contains("ascending"));
    CHECK_FALSE(fs::exists(tmp.path / "bad.h5"));

    // A frame file is not a geometry file.
    dlsm::write_frame_h5(tmp.path / "frame.h5", sample::frame_data(spec, 0, 1));
    CHECK_THAT(
        error_of([&] { dlsm::read_geometry_h5(tmp.path / "frame.h5"); }, ErrorCode::InvalidResult),
        Contains("frame.h5") && Contains("not a dlsm geometry file"));
}

TEST_CASE("geometry with volumes computed row by row: the same file, the same checks",
          "[collector][result_files]") {
    TempDir tmp("collector");
    sample::Spec spec;
    spec.nranks = 2;
    const dlsm::GeometryData g = sample::geometry_data(spec, 0);
    REQUIRE(g.size() > 2);
    std::vector<double> volume = g.volume;
    dlsm::GeometryView v;
    v.rank = g.rank;
    v.nranks = g.nranks;
    v.id = g.id;
    v.position = g.position;
    v.material = g.material;
    v.volume_rows = [&](std::size_t first, std::span<double> out) {
        std::copy_n(volume.begin() + std::ptrdiff_t(first), out.size(), out.begin());
    };
    const fs::path path = tmp.path / "rows.h5";
    dlsm::write_geometry_h5(path, v);
    const dlsm::GeometryData back = dlsm::read_geometry_h5(path);
    CHECK(back.id == g.id);
    CHECK(back.volume == g.volume);

    volume[2] = -1;
    CHECK_THAT(
        error_of([&] { dlsm::write_geometry_h5(tmp.path / "bad.h5", v); }, ErrorCode::Internal),
        Contains("volume[2]") && Contains("not finite and > 0"));
    CHECK_FALSE(fs::exists(tmp.path / "bad.h5"));
    CHECK_FALSE(fs::exists(tmp.path / "bad.h5.tmp"));
    v.volume = g.volume;
    CHECK_THAT(
        error_of([&] { dlsm::write_geometry_h5(tmp.path / "bad.h5", v); }, ErrorCode::Internal),
        Contains("volume is given both"));
}

TEST_CASE("run.json round trip", "[collector][result_files]") {
    TempDir tmp("collector");
    sample::Spec spec;
    spec.nranks = 4;
    dlsm::RunManifest m = sample::manifest(spec);
    m.decomposition = {2, 2, 1};
    m.dt = 1.0 / 3.0 * 1e-6;
    m.status = dlsm::RunStatus::Failed;
    m.message = "rank 2: NaN in velocity";
    dlsm::write_run_manifest(tmp.path, m);
    const dlsm::RunManifest back = dlsm::read_run_manifest(tmp.path);
    CHECK(back.model == m.model);
    CHECK(back.nranks == 4);
    CHECK(back.decomposition == m.decomposition);
    CHECK(back.particles == m.particles);
    CHECK(back.dt == m.dt); // bit-exact through the JSON text
    CHECK(back.fields == m.fields);
    REQUIRE(back.frames.size() == m.frames.size());
    CHECK(back.frames[1].time == m.frames[1].time);
    CHECK(back.frames[1].step == m.frames[1].step);
    CHECK(back.history_columns == m.history_columns);
    CHECK(back.status == dlsm::RunStatus::Failed);
    CHECK(back.message == m.message);
    CHECK(back.finished == m.finished);
    const auto doc = nlohmann::json::parse(read_bytes(tmp.path / "run.json"));
    CHECK(doc["format"] == "dlsm-run");
    CHECK(doc["version"] == 1);
    CHECK(doc["status"] == "failed");
    CHECK(doc["fields"] == nlohmann::json({"displacement", "velocity", "strain", "damage"}));
}

TEST_CASE("run.json reader refuses foreign, newer and invalid manifests", "[collector]") {
    TempDir tmp("collector");
    dlsm::write_run_manifest(tmp.path, sample::manifest(sample::Spec{}));
    const auto good = nlohmann::json::parse(read_bytes(tmp.path / "run.json"));
    auto with = [&](const std::function<void(nlohmann::json&)>& edit) {
        nlohmann::json doc = good;
        edit(doc);
        write_bytes(tmp.path / "run.json", doc.dump());
        return error_of([&] { dlsm::read_run_manifest(tmp.path); }, ErrorCode::InvalidResult);
    };
    CHECK_THAT(with([](auto& d) { d["format"] = "dlsm-model"; }),
               Contains("run.json") && Contains("not a dlsm run manifest") &&
                   Contains("dlsm-model"));
    CHECK_THAT(with([](auto& d) { d["version"] = 2; }),
               Contains("format version 2 is newer than the newest supported version 1"));
    CHECK_THAT(with([](auto& d) { d.erase("nranks"); }), Contains("missing key \"nranks\""));
    CHECK_THAT(with([](auto& d) { d["nranks"] = 2; }), Contains("decomposition"));
    CHECK_THAT(with([](auto& d) { d["fields"] = {"pressure"}; }), Contains("pressure"));
    CHECK_THAT(with([](auto& d) { d["status"] = "paused"; }), Contains("paused"));
    CHECK_THAT(with([](auto& d) { d["frames"][1]["step"] = 0; }), Contains("frames[1]"));
    CHECK_THAT(with([](auto& d) { d["dt"] = "fast"; }), Contains("\"dt\""));
    write_bytes(tmp.path / "run.json", "{\"format\": \"dlsm-run\", ");
    CHECK_THAT(error_of([&] { dlsm::read_run_manifest(tmp.path); }, ErrorCode::InvalidResult),
               Contains("invalid JSON"));
    fs::remove(tmp.path / "run.json");
    CHECK_THAT(error_of([&] { dlsm::read_run_manifest(tmp.path); }, ErrorCode::Io),
               Contains("run.json"));

    // "broken_bonds" is accepted as implied by "damage".
    nlohmann::json doc = good;
    doc["fields"] = {"damage", "broken_bonds"};
    write_bytes(tmp.path / "run.json", doc.dump());
    CHECK(dlsm::read_run_manifest(tmp.path).fields == std::vector<Field>{Field::Damage});

    dlsm::RunManifest bad = sample::manifest(sample::Spec{});
    bad.decomposition = {2, 1, 1};
    CHECK_THAT(
        error_of([&] { dlsm::write_run_manifest(tmp.path / "x", bad); }, ErrorCode::Internal),
        Contains("decomposition"));
    CHECK_FALSE(fs::exists(tmp.path / "x" / "run.json"));
}

// ---------------------------------------------------------------------------------------------
// Merging

TEST_CASE("4-rank and 1-rank merges of the same particles are bit-identical", "[collector]") {
    TempDir tmp("collector");
    sample::Spec spec;
    spec.nx = 20;
    spec.ny = 15;
    spec.nz = 10; // 3000 particles: frame datasets above 64 KiB are chunked and compressed
    spec.nranks = 4;
    sample::write(tmp.path / "four", spec);
    spec.nranks = 1;
    sample::write(tmp.path / "one", spec);

    // Precondition: the 4-rank decomposition interleaves ids (no rank holds an id range).
    spec.nranks = 4;
    for (int r = 0; r + 1 < 4; ++r) {
        const auto a = sample::geometry_data(spec, r).id;
        const auto b = sample::geometry_data(spec, r + 1).id;
        REQUIRE(a.back() > b.front());
    }

    std::vector<std::pair<std::size_t, std::size_t>> progress;
    MergeOptions options = no_plots();
    options.progress = [&](std::size_t done, std::size_t total) {
        progress.emplace_back(done, total);
    };
    const MergeReport four = dlsm::merge_results(tmp.path / "four", options);
    const MergeReport one = dlsm::merge_results(tmp.path / "one", no_plots());
    CHECK(progress ==
          std::vector<std::pair<std::size_t, std::size_t>>{{0, 3}, {1, 3}, {2, 3}, {3, 3}});
    CHECK(four.merged_frames == std::vector<int>{0, 1, 2});
    CHECK(four.missing_frames.empty());
    CHECK(four.particles == 3000);
    CHECK(four.h5_path == tmp.path / "four" / "merged" / "results.h5");
    CHECK_FALSE(fs::exists(four.h5_path.string() + ".tmp"));

    const auto a = all_datasets(four.h5_path);
    const auto b = all_datasets(one.h5_path);
    std::set<std::string> names;
    for (const auto& [name, d] : a)
        names.insert(name);
    const std::set<std::string> expected_names = [] {
        std::set<std::string> s{"particles/id", "particles/position", "particles/material",
                                "particles/volume", "particles/vertex"};
        for (const char* f : {"000000", "000001", "000002"}) {
            for (const char* d : {"displacement", "velocity", "strain", "damage", "broken_bonds"})
                s.insert(std::string("frames/") + f + "/" + d);
        }
        return s;
    }();
    CHECK(names == expected_names);
    REQUIRE(a.size() == b.size());
    for (const auto& [name, da] : a) {
        INFO(name);
        REQUIRE(b.count(name) == 1);
        const RawDataset& db = b.at(name);
        CHECK(da.cls == db.cls);
        CHECK(da.dims == db.dims);
        CHECK(da.element_size == db.element_size);
        CHECK(da.bytes == db.bytes); // bit for bit
    }
    CHECK(a.at("frames/000001/displacement").filters >= 2); // shuffle + deflate

    // Ascending ids, and every row holds its own particle's values.
    const std::vector<std::int64_t> ids = values_of<std::int64_t>(a.at("particles/id"));
    CHECK(ids == sorted_ids(spec));
    CHECK(a.at("particles/position").dims == std::vector<hsize_t>{3000, 3});
    const auto position = values_of<double>(a.at("particles/position"));
    const auto material = values_of<std::int32_t>(a.at("particles/material"));
    std::map<std::int64_t, sample::Particle> by_id;
    for (const auto& p : sample::particles(spec))
        by_id.emplace(p.id, p);
    const auto vertex = values_of<std::int64_t>(a.at("particles/vertex"));
    for (std::size_t k = 0; k < ids.size(); ++k) {
        const sample::Particle& p = by_id.at(ids[k]);
        REQUIRE(position[3 * k] == p.position[0]);
        REQUIRE(position[3 * k + 2] == p.position[2]);
        REQUIRE(material[k] == p.material);
        REQUIRE(vertex[k] == static_cast<std::int64_t>(k));
    }
    for (int f = 0; f < 3; ++f) {
        const std::string g = "frames/00000" + std::to_string(f) + "/";
        const auto disp = values_of<double>(a.at(g + "displacement"));
        const auto vel = values_of<double>(a.at(g + "velocity"));
        const auto strain = values_of<double>(a.at(g + "strain"));
        const auto damage = values_of<float>(a.at(g + "damage"));
        const auto broken = values_of<std::int32_t>(a.at(g + "broken_bonds"));
        CHECK(a.at(g + "strain").dims == std::vector<hsize_t>{3000, 6});
        for (std::size_t k = 0; k < ids.size(); ++k) {
            const std::int64_t id = ids[k];
            REQUIRE(disp[3 * k + 1] == sample::displacement(id, f)[1]);
            REQUIRE(vel[3 * k + 2] == sample::velocity(id, f)[2]);
            REQUIRE(damage[k] == sample::damage(id, f));
            REQUIRE(broken[k] == sample::broken_bonds(id, f));
            // Voigt (xx yy zz yz xz xy) in the frame files → Tensor6 (xx xy xz yy yz zz).
            const dlsm::Sym6 v = sample::strain_voigt(id, f);
            const double xx = v[0], yy = v[1], zz = v[2], yz = v[3], xz = v[4], xy = v[5];
            const double* s = &strain[6 * k];
            REQUIRE(s[0] == xx);
            REQUIRE(s[1] == xy);
            REQUIRE(s[2] == xz);
            REQUIRE(s[3] == yy);
            REQUIRE(s[4] == yz);
            REQUIRE(s[5] == zz);
        }
    }
}

TEST_CASE("merged file attributes and XDMF sidecar", "[collector]") {
    TempDir tmp("collector");
    sample::Spec spec;
    spec.nranks = 2;
    sample::write(tmp.path, spec);
    const MergeReport report = dlsm::merge_results(tmp.path, no_plots());
    const fs::path h5 = report.h5_path;
    CHECK(string_attribute_of(h5, "format") == "dlsm-merged");
    CHECK(attribute_of<std::int64_t>(h5, "/", "version") == std::vector<std::int64_t>{1});
    CHECK(attribute_of<std::int64_t>(h5, "/frames", "frames") ==
          std::vector<std::int64_t>{0, 1, 2});
    CHECK(attribute_of<std::int64_t>(h5, "/frames", "steps") ==
          std::vector<std::int64_t>{0, 100, 200});
    CHECK(attribute_of<double>(h5, "/frames", "times") == std::vector<double>{0, 0.25, 0.5});
    CHECK(attribute_of<std::int64_t>(h5, "/frames/000002", "step") ==
          std::vector<std::int64_t>{200});
    CHECK(attribute_of<double>(h5, "/frames/000002", "time") == std::vector<double>{0.5});

    REQUIRE(report.xdmf_path == tmp.path / "merged" / "results.xdmf");
    const std::string x = read_bytes(report.xdmf_path);
    CHECK(count_of(x, "CollectionType=\"Temporal\"") == 1);
    CHECK(count_of(x, "GridType=\"Uniform\"") == 3);
    CHECK(count_of(x, "TopologyType=\"Polyvertex\" NumberOfElements=\"72\"") == 3);
    CHECK(count_of(x, "GeometryType=\"XYZ\"") == 3);
    CHECK(count_of(x, ">results.h5:/particles/position<") == 3);
    CHECK(count_of(x, "<Time Value=\"0.25\"/>") == 1);
    CHECK(count_of(x, ">results.h5:/frames/000001/strain<") == 1);
    CHECK(count_of(x, "Name=\"strain\" AttributeType=\"Tensor6\" Center=\"Node\"") == 3);
    CHECK(count_of(x, "Name=\"displacement\" AttributeType=\"Vector\"") == 3);
    CHECK(count_of(x, "Name=\"material\" AttributeType=\"Scalar\"") == 3);
    CHECK(count_of(x, "Name=\"damage\" AttributeType=\"Scalar\"") == 3);
    CHECK(x.find(tmp.path.string()) == std::string::npos); // relative HDF5 name

    // history.csv copied as is.
    CHECK(read_bytes(report.history_path) == read_bytes(tmp.path / "history.csv"));
}

TEST_CASE("only the fields of the run are merged", "[collector]") {
    TempDir tmp("collector");
    sample::Spec spec;
    spec.nranks = 3;
    spec.fields = {Field::Damage, Field::Displacement};
    sample::write(tmp.path, spec);
    const MergeReport report = dlsm::merge_results(tmp.path, no_plots());
    const auto d = all_datasets(report.h5_path);
    CHECK(d.count("frames/000000/displacement") == 1);
    CHECK(d.count("frames/000000/damage") == 1);
    CHECK(d.count("frames/000000/broken_bonds") == 1);
    CHECK(d.count("frames/000000/velocity") == 0);
    CHECK(d.count("frames/000000/strain") == 0);
    const std::string x = read_bytes(report.xdmf_path);
    CHECK(x.find("velocity") == std::string::npos);
    CHECK(x.find("Tensor6\" Center") == std::string::npos);
}

TEST_CASE("a rank without particles", "[collector]") {
    TempDir tmp("collector");
    sample::Spec spec;
    spec.nx = 2;
    spec.nranks = 3; // 2 layers along x for 3 slabs: rank 2 owns nothing
    sample::write(tmp.path, spec);
    REQUIRE(sample::geometry_data(spec, 2).id.empty());
    REQUIRE(dlsm::read_frame_h5(tmp.path / dlsm::frame_file_name(1, 2)).size() == 0);
    const MergeReport report = dlsm::merge_results(tmp.path, no_plots());
    CHECK(report.merged_frames == std::vector<int>{0, 1, 2});
    const auto d = all_datasets(report.h5_path);
    CHECK(values_of<std::int64_t>(d.at("particles/id")) == sorted_ids(spec));
}

TEST_CASE("a run still going: complete frames are merged, the others reported", "[collector]") {
    TempDir tmp("collector");
    sample::Spec spec;
    spec.nranks = 2;
    spec.frames = 3;
    spec.frames_listed = 5;
    spec.status = dlsm::RunStatus::Running;
    sample::write(tmp.path, spec);
    const fs::path f2r1 = tmp.path / dlsm::frame_file_name(2, 1);
    fs::rename(f2r1, f2r1.string() + ".tmp"); // rank 1 is still writing frame 2

    const MergeReport report = dlsm::merge_results(tmp.path, no_plots());
    CHECK(report.run_status == dlsm::RunStatus::Running);
    CHECK(report.merged_frames == std::vector<int>{0, 1});
    REQUIRE(report.missing_frames.size() == 3);
    CHECK(report.missing_frames[0].frame == 2);
    CHECK(report.missing_frames[0].step == 200);
    CHECK(report.missing_frames[0].missing_ranks == std::vector<int>{1});
    CHECK(report.missing_frames[0].in_progress_ranks == std::vector<int>{1});
    CHECK(report.missing_frames[1].frame == 3);
    CHECK(report.missing_frames[1].missing_ranks == std::vector<int>{0, 1});
    CHECK(report.missing_frames[1].in_progress_ranks.empty());
    CHECK(report.missing_frames[2].frame == 4);
    // Frame 2 was begun (rank 0's file, rank 1's temp file); 3 and 4 not by any rank.
    CHECK(report.missing_frames[0].partial());
    CHECK_FALSE(report.missing_frames[1].partial());
    CHECK_FALSE(report.missing_frames[2].partial());
    CHECK(report.run_message.empty());
    CHECK(attribute_of<std::int64_t>(report.h5_path, "/frames", "frames") ==
          std::vector<std::int64_t>{0, 1});
    const auto d = all_datasets(report.h5_path);
    CHECK(d.count("frames/000001/displacement") == 1);
    CHECK(d.count("frames/000002/displacement") == 0);
    CHECK(count_of(read_bytes(report.xdmf_path), "GridType=\"Uniform\"") == 2);

    // The file is finished: the next merge replaces the previous output with 3 frames.
    fs::rename(f2r1.string() + ".tmp", f2r1);
    const MergeReport again = dlsm::merge_results(tmp.path, no_plots());
    CHECK(again.merged_frames == std::vector<int>{0, 1, 2});
    CHECK(attribute_of<std::int64_t>(again.h5_path, "/frames", "frames") ==
          std::vector<std::int64_t>{0, 1, 2});
    CHECK(count_of(read_bytes(again.xdmf_path), "GridType=\"Uniform\"") == 3);
}

TEST_CASE("a run without any complete frame yet", "[collector]") {
    TempDir tmp("collector");
    sample::Spec spec;
    spec.nranks = 2;
    spec.frames = 0;
    spec.frames_listed = 2;
    spec.history = false;
    spec.status = dlsm::RunStatus::Running;
    sample::write(tmp.path, spec);
    const MergeReport report = dlsm::merge_results(tmp.path);
    CHECK(report.merged_frames.empty());
    CHECK(report.missing_frames.size() == 2);
    CHECK(attribute_of<std::int64_t>(report.h5_path, "/frames", "frames").empty());
    CHECK(report.history_path.empty());
    CHECK_FALSE(report.plots_made);
    CHECK_THAT(report.plots_message, Contains("history.csv"));
    CHECK(fs::exists(report.out_dir / "plots" / "energy.gp")); // scripts are always written
}

TEST_CASE("history.csv: a row being appended is not copied", "[collector]") {
    TempDir tmp("collector");
    sample::Spec spec;
    sample::write(tmp.path, spec);
    const std::string complete = read_bytes(tmp.path / "history.csv");
    write_bytes(tmp.path / "history.csv", complete + "120,0.0012,3.5");
    const MergeReport report = dlsm::merge_results(tmp.path, no_plots());
    CHECK(read_bytes(report.history_path) == complete);

    write_bytes(tmp.path / "history.csv", "step,time,kinetic_energy\n0,0,1\n");
    CHECK_THAT(
        error_of([&] { dlsm::merge_results(tmp.path, no_plots()); }, ErrorCode::InvalidResult),
        Contains("history.csv") && Contains("header"));
}

TEST_CASE("corrupt, foreign or inconsistent inputs: clear error, merged/ untouched",
          "[collector]") {
    TempDir tmp("collector");
    sample::Spec spec;
    spec.nranks = 2;
    sample::write(tmp.path, spec);
    const MergeReport first = dlsm::merge_results(tmp.path, no_plots());
    const auto before = snapshot(first.out_dir);
    REQUIRE(before.count("results.h5") == 1);
    REQUIRE(before.count("results.xdmf") == 1);
    REQUIRE(before.count("history.csv") == 1);
    REQUIRE(before.count("plots/energy.gp") == 1);

    // Each case damages one input (the last frame's, so the merge has written most of its
    // output when it fails), merges, and restores the input.
    struct Case {
        const char* name;
        fs::path file;
        std::function<void()> damage;
        std::vector<std::string> message;
    };
    const fs::path last = tmp.path / dlsm::frame_file_name(2, 1);
    const fs::path geometry = tmp.path / dlsm::geometry_file_name(1);
    const std::vector<Case> cases{
        {"text bytes",
         last,
         [&] { write_bytes(last, "this is not HDF5\n"); },
         {last.string(), "is not an HDF5 file"}},
        {"foreign HDF5 file",
         last,
         [&] { dlsm::write_geometry_h5(last, sample::geometry_data(spec, 1)); },
         {last.string(), "not a dlsm frame file", "dlsm-geometry"}},
        {"geometry file replaced by a frame",
         geometry,
         [&] { dlsm::write_frame_h5(geometry, sample::frame_data(spec, 0, 1)); },
         {geometry.string(), "not a dlsm geometry file"}},
        {"ids not those of the geometry",
         last,
         [&] {
             dlsm::FrameData f = sample::frame_data(spec, 2, 1);
             f.id.back() += 1; // an id rank 1 does not own (still ascending)
             dlsm::write_frame_h5(last, f);
         },
         {last.string(), "/id[", "geometry"}},
        {"fewer particles than the geometry",
         last,
         [&] {
             dlsm::FrameData f = sample::frame_data(spec, 2, 1);
             f.id.pop_back();
             f.displacement.pop_back();
             f.velocity.pop_back();
             f.strain.pop_back();
             f.damage.pop_back();
             f.broken_bonds.pop_back();
             dlsm::write_frame_h5(last, f);
         },
         {last.string(), "particles", "geometry"}},
        {"step differs from run.json",
         last,
         [&] {
             dlsm::FrameData f = sample::frame_data(spec, 2, 1);
             f.step += 1;
             dlsm::write_frame_h5(last, f);
         },
         {last.string(), "\"step\" = 201", "run.json"}},
        {"time differs from the other ranks",
         last,
         [&] {
             dlsm::FrameData f = sample::frame_data(spec, 2, 1);
             f.time = 0.5000001;
             dlsm::write_frame_h5(last, f);
         },
         {last.string(), "\"time\""}},
        {"nranks attribute",
         last,
         [&] {
             dlsm::FrameData f = sample::frame_data(spec, 2, 1);
             f.nranks = 3;
             dlsm::write_frame_h5(last, f);
         },
         {last.string(), "nranks"}},
        {"field of run.json missing",
         last,
         [&] {
             dlsm::FrameData f = sample::frame_data(spec, 2, 1);
             f.velocity.clear();
             dlsm::write_frame_h5(last, f);
         },
         {last.string(), "velocity"}},
        {"an id owned by two ranks",
         geometry,
         [&] {
             dlsm::GeometryData g = sample::geometry_data(spec, 1);
             const auto other = sample::geometry_data(spec, 0).id;
             g.id[0] = other[0];
             std::sort(g.id.begin(), g.id.end());
             dlsm::write_geometry_h5(geometry, g);
         },
         {"geometry.rank_000", "also owned by rank"}},
        {"foreign run.json",
         tmp.path / "run.json",
         [&] { write_bytes(tmp.path / "run.json", R"({"format": "dlsm-model", "version": 1})"); },
         {"run.json", "not a dlsm run manifest"}},
    };
    for (const Case& c : cases) {
        SECTION(c.name) {
            const std::string saved = read_bytes(c.file);
            c.damage();
            const std::string message =
                error_of([&] { dlsm::merge_results(tmp.path); }, ErrorCode::InvalidResult);
            for (const std::string& part : c.message)
                CHECK_THAT(message, Contains(part));
            CHECK(snapshot(first.out_dir) == before); // byte-identical, no .tmp left

            // Into a new folder: nothing created.
            MergeOptions options = no_plots();
            options.out_dir = tmp.path / "new" / "merged";
            error_of([&] { dlsm::merge_results(tmp.path, options); }, ErrorCode::InvalidResult);
            CHECK_FALSE(fs::exists(tmp.path / "new"));
            write_bytes(c.file, saved);
            CHECK_NOTHROW(dlsm::merge_results(tmp.path, no_plots()));
        }
    }
}

TEST_CASE("a missing geometry file is an error naming it", "[collector]") {
    TempDir tmp("collector");
    sample::Spec spec;
    spec.nranks = 2;
    sample::write(tmp.path, spec);
    fs::remove(tmp.path / dlsm::geometry_file_name(1));
    CHECK_THAT(
        error_of([&] { dlsm::merge_results(tmp.path, no_plots()); }, ErrorCode::InvalidResult),
        Contains("geometry.rank_0001.h5") && Contains("missing"));
    CHECK_FALSE(fs::exists(tmp.path / "merged"));
}

namespace {

bool is_png_file(const fs::path& path) {
    const std::string head = read_bytes(path).substr(0, 8);
    return head == std::string("\x89PNG\r\n\x1a\n", 8);
}

bool gnuplot_installed() {
    const char* env = std::getenv("PATH");
    std::stringstream path(env != nullptr ? env : "/usr/bin:/bin");
    for (std::string dir; std::getline(path, dir, ':');) {
        if (!dir.empty() && ::access((fs::path(dir) / "gnuplot").c_str(), X_OK) == 0)
            return true;
    }
    return false;
}

} // namespace

TEST_CASE("gnuplot scripts are always written; PNGs when gnuplot runs", "[collector]") {
    TempDir tmp("collector");
    sample::Spec spec;
    spec.nranks = 2;
    spec.boundaries = {"top", "bottom plate'`touch evil`"};
    spec.probes = {"p1", "tip"};
    sample::write(tmp.path, spec);
    const fs::path plots = tmp.path / "merged" / "plots";
    const std::set<std::string> expected{"energy.gp",
                                         "broken_bonds.gp",
                                         "stress_strain_top.gp",
                                         "stress_strain_bottom_plate__touch_evil_.gp",
                                         "probe_p1.gp",
                                         "probe_tip.gp"};
    auto scripts = [&] {
        std::set<std::string> s;
        for (const auto& e : fs::directory_iterator(plots)) {
            if (e.path().extension() == ".gp")
                s.insert(e.path().filename().string());
        }
        return s;
    };

    SECTION("no gnuplot program") {
        MergeOptions options;
        options.gnuplot = "/nonexistent";
        const MergeReport report = dlsm::merge_results(tmp.path, options);
        CHECK(report.merged_frames.size() == 3);
        CHECK(scripts() == expected);
        CHECK(report.plot_scripts.size() == expected.size());
        CHECK_FALSE(report.plots_made);
        CHECK(report.plot_images.empty());
        CHECK_THAT(report.plots_message, Contains("/nonexistent") && Contains("not found"));
        for (const auto& e : fs::directory_iterator(plots))
            CHECK(e.path().extension() != ".png");

        const std::string energy = read_bytes(plots / "energy.gp");
        CHECK_THAT(energy, Contains("'../history.csv'"));
        CHECK_THAT(energy, Contains("set terminal pngcairo"));
        CHECK_THAT(energy, Contains("set terminal png "));
        CHECK_THAT(energy, Contains("set output 'energy.png'"));
        // time is column 2, kinetic/strain/total energy columns 3, 4, 5.
        CHECK_THAT(energy, Contains("using 2:3") && Contains("using 2:4") && Contains("using 2:5"));
        const std::string probe = read_bytes(plots / "probe_tip.gp");
        const auto columns = sample::history_columns(spec);
        const auto vx = std::find(columns.begin(), columns.end(), "tip_vx") - columns.begin() + 3;
        CHECK_THAT(probe, Contains("using 2:" + std::to_string(vx)));
        CHECK_THAT(probe, Contains("using 2:" + std::to_string(vx + 2)));
        const std::string evil = read_bytes(plots / "stress_strain_bottom_plate__touch_evil_.gp");
        CHECK(evil.find('`') == std::string::npos);
    }
    SECTION("gnuplot from PATH") {
        if (!gnuplot_installed()) {
            WARN("gnuplot is not installed (Debian: gnuplot-nox): PNG creation not checked");
            return;
        }
        const MergeReport report = dlsm::merge_results(tmp.path);
        INFO(report.plots_message);
        CHECK(scripts() == expected);
        CHECK(report.plots_made);
        CHECK(report.plots_message.empty());
        CHECK(report.plot_images.size() == expected.size());
        for (const std::string& s : expected) {
            const fs::path png = plots / (fs::path(s).stem().string() + ".png");
            INFO(png);
            CHECK(fs::exists(png));
            CHECK(is_png_file(png));
        }
        CHECK_FALSE(fs::exists(plots / "evil"));
        CHECK_FALSE(fs::exists(tmp.path / "evil"));
    }
    SECTION("gnuplot failing") {
        // A "gnuplot" that fails: the merge succeeds and reports the failure.
        const fs::path fake = tmp.path / "fake-gnuplot";
        write_bytes(fake, "#!/bin/sh\necho 'fake gnuplot failure' >&2\nexit 3\n");
        fs::permissions(fake, fs::perms::owner_all);
        MergeOptions options;
        options.gnuplot = fake.string();
        const MergeReport report = dlsm::merge_results(tmp.path, options);
        CHECK(report.merged_frames.size() == 3);
        CHECK_FALSE(report.plots_made);
        CHECK_THAT(report.plots_message, Contains("exit status 3") &&
                                             Contains("fake gnuplot failure") &&
                                             Contains("energy.gp"));
        CHECK(scripts() == expected);
    }
}
