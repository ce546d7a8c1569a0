// particles.h5 reader and writer (model_data.hpp). Layout (docs/FORMATS.md):
//
//   / attributes: format = "dlsm-particles" (string), version = 1 (int32)
//   /particles/id        int64   [N]
//   /particles/position  float64 [N,3]   m, reference positions
//   /particles/volume    float64 [N]     m^3
//   /particles/radius    float64 [N]     m
//   /particles/material  int32   [N]
//   /bonds/pairs         int64   [M,2]   global ids, a < b
//   /bonds/material      int32   [M]
//
// The reader checks the format (names, classes, ranks, shapes, lengths) and the ModelLimits
// (counts, declared against stored bytes) before it allocates anything for the data;
// consistency of the values is validate_model()'s job.
#include <algorithm>
#include <cstdint>
#include <cstdio>
#include <initializer_list>
#include <string>
#include <system_error>
#include <vector>

#include "dlsm/base/error.hpp"
#include "dlsm/h5/h5_util.hpp"
#include "dlsm/model/model_data.hpp"

namespace dlsm {

namespace {

constexpr const char* kFormat = "dlsm-particles";

void check_lengths(const ModelData& data, const std::string& name) {
    const ParticleSet& p = data.particles;
    const std::size_t n = p.size();
    auto check = [&](std::size_t size, const char* dataset, std::size_t expected,
                     const char* like) {
        if (size != expected) {
            throw Error(ErrorCode::Internal, name + ": cannot write: " + dataset + " has " +
                                                 std::to_string(size) + " rows, " + like + " has " +
                                                 std::to_string(expected));
        }
    };
    check(p.position.size(), "/particles/position", n, "/particles/id");
    check(p.volume.size(), "/particles/volume", n, "/particles/id");
    check(p.radius.size(), "/particles/radius", n, "/particles/id");
    check(p.material.size(), "/particles/material", n, "/particles/id");
    check(data.bonds.material.size(), "/bonds/material", data.bonds.size(), "/bonds/pairs");
}

// Error(InvalidModel) when `dataset` declares more rows than `limit`.
void check_count(const h5::Group& root, const char* dataset, std::size_t rows, std::uint64_t limit,
                 const char* what, const char* field) {
    if (rows > limit) {
        root.fail("dataset " + std::string(dataset) + " declares " + std::to_string(rows) + " " +
                  what + ", more than the limit of " + std::to_string(limit) + " (" + field + ")");
    }
}

std::uint64_t file_size_of(const std::filesystem::path& path) {
    std::error_code ec;
    const std::uintmax_t size = std::filesystem::file_size(path, ec);
    if (ec)
        throw Error(ErrorCode::Io, path.string() + ": cannot read its size: " + ec.message());
    return size;
}

// "1.5 GiB", "12 KiB", "300 B".
std::string bytes_string(double bytes) {
    const char* units[] = {"B", "KiB", "MiB", "GiB", "TiB", "PiB", "EiB"};
    int u = 0;
    while (bytes >= 1024 && u < 6) {
        bytes /= 1024;
        ++u;
    }
    char buffer[32];
    std::snprintf(buffer, sizeof buffer, u == 0 ? "%.0f %s" : "%.1f %s", bytes, units[u]);
    return buffer;
}

// One dataset as the limits see it: the bytes its declared shape takes in memory.
struct Declared {
    const h5::Group& group;
    const char* name;
    std::size_t rows;
    std::size_t cols;
    std::size_t element_bytes;
};

// The bytes `name` stores in the file (compressed, allocated chunks only), 0 if unknown.
std::uint64_t stored_bytes(const h5::Group& group, const char* name) {
    const h5::DatasetHandle dataset(H5Dopen2(group.id(), name, H5P_DEFAULT));
    return dataset.valid() ? H5Dget_storage_size(dataset.get()) : 0;
}

// Error(InvalidModel) when the datasets declare more than limits.max_expansion times the bytes
// they store (at most the file's size: a chunk index may claim more than the file holds),
// unless they declare at most limits.free_bytes. Names the largest dataset and its shape.
void check_expansion(const h5::Group& root, const ModelLimits& limits, std::uint64_t file_bytes,
                     std::initializer_list<Declared> datasets) {
    // Rows are ≤ PTRDIFF_MAX / row bytes (DatasetReader): long double sums cannot overflow.
    long double declared = 0;
    std::uint64_t stored = 0;
    const Declared* largest = nullptr;
    long double largest_bytes = -1;
    for (const Declared& d : datasets) {
        const long double bytes =
            static_cast<long double>(d.rows) * static_cast<long double>(d.cols * d.element_bytes);
        declared += bytes;
        stored += std::min<std::uint64_t>(stored_bytes(d.group, d.name), file_bytes);
        if (bytes > largest_bytes) {
            largest_bytes = bytes;
            largest = &d;
        }
    }
    stored = std::min(stored, file_bytes);
    const long double allowed = std::max<long double>(
        static_cast<long double>(limits.free_bytes),
        static_cast<long double>(limits.max_expansion) * static_cast<long double>(stored));
    if (declared <= allowed || largest == nullptr)
        return;
    const std::string shape = "[" + std::to_string(largest->rows) +
                              (largest->cols > 1 ? ", " + std::to_string(largest->cols) : "") + "]";
    char ratio[32];
    std::snprintf(ratio, sizeof ratio, "%g", limits.max_expansion);
    root.fail("the datasets declare " + bytes_string(static_cast<double>(declared)) +
              " (the largest, dataset " + largest->group.path_of(largest->name) + ", has shape " +
              shape + ") but store only " + bytes_string(static_cast<double>(stored)) +
              ": more than " + ratio + " times what they store (max_expansion) and more than " +
              bytes_string(static_cast<double>(limits.free_bytes)) +
              " (free_bytes); a compression bomb or unwritten chunks? refused before reading");
}

template <class T> void read_all(const h5::DatasetReader& reader, std::vector<T>& out) {
    out.resize(reader.rows());
    reader.read(out.data());
}

} // namespace

void write_particles_h5(const std::filesystem::path& path, const ModelData& data) {
    check_lengths(data, path.string());
    h5::write_file_atomic_h5(path, ErrorCode::InvalidModel, [&](const h5::Group& root) {
        h5::write_attribute_string(root, "format", kFormat);
        h5::write_attribute_i32(root, "version", kParticlesFormatVersion);

        const h5::Group particles = h5::create_group(root, "particles");
        h5::write_column(particles, "id", data.particles.id);
        h5::write_rows(particles, "position", data.particles.position);
        h5::write_column(particles, "volume", data.particles.volume);
        h5::write_column(particles, "radius", data.particles.radius);
        h5::write_column(particles, "material", data.particles.material);

        const h5::Group bonds = h5::create_group(root, "bonds");
        h5::write_rows(bonds, "pairs", data.bonds.pairs);
        h5::write_column(bonds, "material", data.bonds.material);
    });
}

ModelData read_particles_h5(const std::filesystem::path& path, const ModelLimits& limits) {
    const h5::File file = h5::open_file(path, ErrorCode::InvalidModel);
    const h5::Group root = file.root();
    h5::check_format(root, kFormat, "dlsm particles", kParticlesFormatVersion);

    // Every dataset is opened (names, classes, shapes) and the limits checked before any of
    // them is read: nothing is allocated for a shape the file declares until it is accepted.
    const h5::Group pg = h5::open_group(root, "particles");
    const h5::DatasetReader id(pg, "id", h5::Element::Int64, 0, std::nullopt);
    check_count(root, "/particles/id", id.rows(), limits.max_particles, "particles",
                "max_particles");
    const h5::ExpectedRows n{id.rows(), "/particles/id"};
    const h5::DatasetReader position(pg, "position", h5::Element::Float64, 3, n);
    const h5::DatasetReader volume(pg, "volume", h5::Element::Float64, 0, n);
    const h5::DatasetReader radius(pg, "radius", h5::Element::Float64, 0, n);
    const h5::DatasetReader material(pg, "material", h5::Element::Int32, 0, n);

    const h5::Group bg = h5::open_group(root, "bonds");
    const h5::DatasetReader pairs(bg, "pairs", h5::Element::Int64, 2, std::nullopt);
    check_count(root, "/bonds/pairs", pairs.rows(), limits.max_bonds, "bonds", "max_bonds");
    const h5::DatasetReader bond_material(bg, "material", h5::Element::Int32, 0,
                                          h5::ExpectedRows{pairs.rows(), "/bonds/pairs"});

    const std::uint64_t file_bytes = file_size_of(path);
    check_expansion(root, limits, file_bytes,
                    {{pg, "id", id.rows(), 1, sizeof(std::int64_t)},
                     {pg, "position", id.rows(), 3, sizeof(double)},
                     {pg, "volume", id.rows(), 1, sizeof(double)},
                     {pg, "radius", id.rows(), 1, sizeof(double)},
                     {pg, "material", id.rows(), 1, sizeof(std::int32_t)},
                     {bg, "pairs", pairs.rows(), 2, sizeof(std::int64_t)},
                     {bg, "material", pairs.rows(), 1, sizeof(std::int32_t)}});

    ModelData data;
    ParticleSet& p = data.particles;
    read_all(id, p.id);
    read_all(position, p.position);
    read_all(volume, p.volume);
    read_all(radius, p.radius);
    read_all(material, p.material);
    BondSet& b = data.bonds;
    read_all(pairs, b.pairs);
    read_all(bond_material, b.material);
    return data;
}

} // namespace dlsm
