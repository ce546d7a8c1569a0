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
// The reader checks the format (names, classes, ranks, shapes, lengths); consistency of the
// values is validate_model()'s job.
#include <string>

#include "dlsm/common/error.hpp"
#include "dlsm/common/model_data.hpp"
#include "h5_util.hpp"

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

ModelData read_particles_h5(const std::filesystem::path& path) {
    const h5::File file = h5::open_file(path, ErrorCode::InvalidModel);
    const h5::Group root = file.root();
    h5::check_format(root, kFormat, "dlsm particles", kParticlesFormatVersion);

    ModelData data;
    {
        const h5::Group g = h5::open_group(root, "particles");
        ParticleSet& p = data.particles;
        p.id = h5::read_column<std::int64_t>(g, "id");
        const h5::ExpectedRows n{p.id.size(), "/particles/id"};
        p.position = h5::read_rows<double, 3>(g, "position", n);
        p.volume = h5::read_column<double>(g, "volume", n);
        p.radius = h5::read_column<double>(g, "radius", n);
        p.material = h5::read_column<std::int32_t>(g, "material", n);
    }
    {
        const h5::Group g = h5::open_group(root, "bonds");
        BondSet& b = data.bonds;
        b.pairs = h5::read_rows<std::int64_t, 2>(g, "pairs");
        b.material = h5::read_column<std::int32_t>(g, "material",
                                                   h5::ExpectedRows{b.size(), "/bonds/pairs"});
    }
    return data;
}

} // namespace dlsm
