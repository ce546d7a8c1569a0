// Partition files of the domain cutter (partition.hpp).
#include "dlsm/model/partition.hpp"

#include <cstdio>
#include <fstream>
#include <sstream>

#include <nlohmann/json.hpp>

#include "dlsm/base/atomic_file.hpp"
#include "dlsm/base/error.hpp"
#include "dlsm/base/hash.hpp"
#include "dlsm/h5/h5_util.hpp"

namespace dlsm {

namespace fs = std::filesystem;

fs::path partition_dir_name(const std::array<int, 3>& d) {
    return fs::path("partition") /
           (std::to_string(d[0]) + "x" + std::to_string(d[1]) + "x" + std::to_string(d[2]));
}

fs::path partition_file_name(int rank) {
    char buf[32];
    std::snprintf(buf, sizeof buf, "rank_%04d.h5", rank);
    return buf;
}

namespace {

void write_vec3_attr(const h5::Group& g, const std::string& name, const Vec3& v) {
    for (int k = 0; k < 3; ++k)
        h5::write_attribute_f64(g, name + "_" + char('x' + k), v[k]);
}
Vec3 read_vec3_attr(const h5::Group& g, const std::string& name) {
    Vec3 v;
    for (int k = 0; k < 3; ++k)
        v[k] = h5::read_attribute_float(g, name + "_" + char('x' + k));
    return v;
}

} // namespace

void write_partition_h5(const fs::path& path, const PartitionData& p, const BondSources& sources) {
    const auto n = p.id.size();
    const std::size_t m = sources.partner
                              ? (p.bond_offset.empty() ? 0 : std::size_t(p.bond_offset.back()))
                              : p.bond_partner.size();
    if (p.position.size() != n || p.volume.size() != n || p.radius.size() != n ||
        p.material.size() != n || p.bond_offset.size() != n + 1 ||
        (sources.partner && !p.bond_partner.empty()) ||
        (sources.vector ? !p.bond_vector.empty() : p.bond_vector.size() != m) ||
        (sources.material ? !p.bond_material.empty() : p.bond_material.size() != m)) {
        throw Error(ErrorCode::Internal, path.string() + ": inconsistent partition arrays");
    }
    h5::write_file_atomic_h5(path, ErrorCode::InvalidModel, [&](const h5::Group& root) {
        h5::write_attribute_string(root, "format", "dlsm-partition");
        h5::write_attribute_i32(root, "version", kPartitionFormatVersion);
        h5::write_attribute_i32(root, "rank", p.rank);
        h5::write_attribute_i32(root, "nranks", p.nranks);
        for (int k = 0; k < 3; ++k) {
            h5::write_attribute_i32(root, std::string("decomposition_") + char('x' + k),
                                    p.decomposition[k]);
            h5::write_attribute_i32(root, std::string("coords_") + char('x' + k), p.coords[k]);
        }
        h5::write_attribute_string(root, "model_fingerprint", p.model_fingerprint);
        write_vec3_attr(root, "subdomain_lo", p.subdomain_lo);
        write_vec3_attr(root, "subdomain_hi", p.subdomain_hi);
        write_vec3_attr(root, "bounds_min", p.global_bounds.min);
        write_vec3_attr(root, "bounds_max", p.global_bounds.max);
        h5::write_attribute_i64(root, "global_particles", p.global_particles);
        h5::write_attribute_i64(root, "global_bonds", p.global_bonds);
        h5::write_attribute_f64(root, "measured_alpha", p.measured_alpha);
        h5::write_column(root, "id", p.id);
        h5::write_rows(root, "position", p.position);
        h5::write_column(root, "volume", p.volume);
        h5::write_column(root, "radius", p.radius);
        h5::write_column(root, "material", p.material);
        h5::write_column(root, "bond_offset", p.bond_offset);
        // A column from its source, chunk by chunk, or whole.
        if (sources.partner) {
            h5::write_chunked<std::int64_t>(root, "bond_partner", m, sources.chunk_rows,
                                            sources.partner);
        } else {
            h5::write_column(root, "bond_partner", p.bond_partner);
        }
        if (sources.vector) {
            h5::write_chunked<double, 3>(root, "bond_vector", m, sources.chunk_rows,
                                         sources.vector);
        } else {
            h5::write_rows(root, "bond_vector", p.bond_vector);
        }
        if (sources.material) {
            h5::write_chunked<std::int32_t>(root, "bond_material", m, sources.chunk_rows,
                                            sources.material);
        } else {
            h5::write_column(root, "bond_material", p.bond_material);
        }
        h5::write_rows(root, "ghost_needs", p.ghost_needs);
    });
}

PartitionData read_partition_h5(const fs::path& path, const BondSinks& sinks) {
    h5::File file = h5::open_file(path, ErrorCode::InvalidModel);
    PartitionData p;
    {
        const h5::Group root = file.root();
        h5::check_format(root, "dlsm-partition", "dlsm partition", kPartitionFormatVersion);
        p.rank = int(h5::read_attribute_int(root, "rank"));
        p.nranks = int(h5::read_attribute_int(root, "nranks"));
        for (int k = 0; k < 3; ++k) {
            p.decomposition[k] =
                int(h5::read_attribute_int(root, std::string("decomposition_") + char('x' + k)));
            p.coords[k] = int(h5::read_attribute_int(root, std::string("coords_") + char('x' + k)));
        }
        p.model_fingerprint = h5::read_attribute_string(root, "model_fingerprint");
        p.subdomain_lo = read_vec3_attr(root, "subdomain_lo");
        p.subdomain_hi = read_vec3_attr(root, "subdomain_hi");
        p.global_bounds.min = read_vec3_attr(root, "bounds_min");
        p.global_bounds.max = read_vec3_attr(root, "bounds_max");
        p.global_particles = h5::read_attribute_int(root, "global_particles");
        p.global_bonds = h5::read_attribute_int(root, "global_bonds");
        p.measured_alpha = h5::read_attribute_float(root, "measured_alpha");
        p.id = h5::read_column<std::int64_t>(root, "id");
        const h5::ExpectedRows n{p.id.size(), "/id"};
        p.position = h5::read_rows<double, 3>(root, "position", n);
        p.volume = h5::read_column<double>(root, "volume", n);
        p.radius = h5::read_column<double>(root, "radius", n);
        p.material = h5::read_column<std::int32_t>(root, "material", n);
        p.bond_offset = h5::read_column<std::int64_t>(root, "bond_offset",
                                                      h5::ExpectedRows{p.id.size() + 1, "/id + 1"});
        // bond_partner sets the row count the other bond columns must have.
        const h5::DatasetReader partners(root, "bond_partner", h5::Element::Int64, 0, std::nullopt);
        const std::size_t rows = partners.rows();
        const h5::ExpectedRows m{rows, "/bond_partner"};
        if (p.bond_offset.front() != 0 || p.bond_offset.back() != static_cast<std::int64_t>(rows)) {
            throw Error(ErrorCode::InvalidModel, path.string() + ": /bond_offset is inconsistent");
        }
        const std::size_t step = sinks.chunk_rows;
        h5::read_whole_or_chunked(partners, p.bond_partner, sinks.partner, p, step);
        h5::read_whole_or_chunked(
            h5::DatasetReader(root, "bond_vector", h5::Element::Float64, 3, m), p.bond_vector,
            sinks.vector, p, step);
        h5::read_whole_or_chunked(
            h5::DatasetReader(root, "bond_material", h5::Element::Int32, 0, m), p.bond_material,
            sinks.material, p, step);
        p.ghost_needs = h5::read_rows<std::int64_t, 2>(root, "ghost_needs");
    }
    file.close();
    return p;
}

void write_partition_index(const fs::path& dir, const PartitionIndex& index) {
    nlohmann::json j{{"format", "dlsm-partition-index"},
                     {"version", kPartitionFormatVersion},
                     {"nranks", index.nranks},
                     {"decomposition", index.decomposition},
                     {"model_fingerprint", index.model_fingerprint}};
    write_file_atomic(dir / "partition.json", j.dump(2) + "\n");
}

PartitionIndex read_partition_index(const fs::path& dir) {
    const fs::path path = dir / "partition.json";
    std::ifstream in(path);
    if (!in)
        throw Error(ErrorCode::Io, path.string() + ": no partition here");
    std::stringstream text;
    text << in.rdbuf();
    try {
        const auto j = nlohmann::json::parse(text.str());
        if (j.at("format") != "dlsm-partition-index") {
            throw Error(ErrorCode::InvalidModel, path.string() + ": not a partition index");
        }
        return {j.at("nranks").get<int>(), j.at("decomposition").get<std::array<int, 3>>(),
                j.at("model_fingerprint").get<std::string>()};
    } catch (const nlohmann::json::exception& e) {
        throw Error(ErrorCode::InvalidModel, path.string() + ": invalid: " + e.what());
    }
}

std::string model_fingerprint(const fs::path& model_dir) {
    Sha256 h;
    h.update(sha256_file(model_dir / kModelJson));
    h.update(sha256_file(model_dir / kParticlesH5));
    return h.hex();
}

} // namespace dlsm
