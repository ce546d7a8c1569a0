// Checkpoint files and their index (checkpoint.hpp).
#include "dlsm/results/checkpoint.hpp"

#include <cstdio>
#include <fstream>
#include <sstream>

#include <nlohmann/json.hpp>

#include "dlsm/base/atomic_file.hpp"
#include "dlsm/base/error.hpp"
#include "dlsm/base/hash.hpp"
#include "dlsm/h5/h5_util.hpp"
#include "dlsm/results/result_files.hpp"

namespace dlsm {

namespace fs = std::filesystem;

fs::path checkpoint_file_name(std::int64_t step, int rank) {
    char buf[64];
    std::snprintf(buf, sizeof buf, "ckpt_%012lld.rank_%04d.h5", static_cast<long long>(step), rank);
    return fs::path("checkpoint") / buf;
}

CheckpointView view_of(const CheckpointData& c) {
    CheckpointView v;
    v.step = c.step;
    v.dt = c.dt;
    v.rank = c.rank;
    v.nranks = c.nranks;
    v.decomposition = c.decomposition;
    v.model_fingerprint = c.model_fingerprint;
    v.broken_copies = c.broken_copies;
    v.id = c.id;
    v.u = c.u;
    v.v = c.v;
    v.bond_partner = c.bond_partner;
    v.bond_state = c.bond_state;
    v.damage_n = c.damage_n;
    v.damage_s = c.damage_s;
    v.bond_slip = c.bond_slip;
    v.contacts_built_step = c.contacts_built_step;
    v.contact_offset = c.contact_offset;
    v.contact_partner = c.contact_partner;
    v.contact_image = c.contact_image;
    v.contact_slip = c.contact_slip;
    v.contact_u_at_build = c.contact_u_at_build;
    return v;
}

void write_checkpoint_h5(const fs::path& path, const CheckpointData& c,
                         const CheckpointBondSources* bonds) {
    write_checkpoint_h5(path, view_of(c), bonds);
}

void write_checkpoint_h5(const fs::path& path, const CheckpointView& c,
                         const CheckpointBondSources* bonds) {
    const std::size_t n = c.id.size();
    const bool columns_ok = bonds != nullptr
                                ? c.bond_partner.empty() && c.bond_state.empty() &&
                                      c.damage_n.empty() && c.damage_s.empty() && bonds->partner &&
                                      bonds->state && bonds->damage_n && bonds->damage_s
                                : c.bond_state.size() == c.bond_partner.size() &&
                                      c.damage_n.size() == c.bond_partner.size() &&
                                      c.damage_s.size() == c.bond_partner.size();
    if (c.u.size() != n || c.v.size() != n || !columns_ok) {
        throw Error(ErrorCode::Internal, path.string() + ": inconsistent checkpoint arrays");
    }
    h5::write_file_atomic_h5(path, ErrorCode::InvalidResult, [&](const h5::Group& root) {
        h5::write_attribute_string(root, "format", "dlsm-checkpoint");
        h5::write_attribute_i32(root, "version", kCheckpointFormatVersion);
        h5::write_attribute_i64(root, "step", c.step);
        h5::write_attribute_f64(root, "dt", c.dt);
        h5::write_attribute_i32(root, "rank", c.rank);
        h5::write_attribute_i32(root, "nranks", c.nranks);
        for (int k = 0; k < 3; ++k) {
            h5::write_attribute_i32(root, std::string("decomposition_") + char('x' + k),
                                    c.decomposition[k]);
        }
        h5::write_attribute_string(root, "model_fingerprint", c.model_fingerprint);
        h5::write_attribute_i64(root, "broken_copies", c.broken_copies);
        h5::write_attribute_i64(root, "contacts_built_step", c.contacts_built_step);
        h5::write_column(root, "id", c.id);
        h5::write_rows(root, "u", c.u);
        h5::write_rows(root, "v", c.v);
        if (bonds != nullptr) {
            const std::size_t m = bonds->rows, step = bonds->chunk_rows;
            h5::write_chunked<std::int64_t>(root, "bond_partner", m, step, bonds->partner);
            h5::write_chunked<std::int32_t>(root, "bond_state", m, step, bonds->state);
            h5::write_chunked<double>(root, "damage_n", m, step, bonds->damage_n);
            h5::write_chunked<double>(root, "damage_s", m, step, bonds->damage_s);
        } else {
            h5::write_column(root, "bond_partner", c.bond_partner);
            h5::write_column(root, "bond_state", c.bond_state);
            h5::write_column(root, "damage_n", c.damage_n);
            h5::write_column(root, "damage_s", c.damage_s);
        }
        h5::write_rows(root, "bond_slip", c.bond_slip);
        h5::write_column(root, "contact_offset", c.contact_offset);
        h5::write_column(root, "contact_partner", c.contact_partner);
        h5::write_rows(root, "contact_image", c.contact_image);
        h5::write_rows(root, "contact_slip", c.contact_slip);
        h5::write_rows(root, "contact_u_at_build", c.contact_u_at_build);
    });
}

CheckpointData read_checkpoint_h5(const fs::path& path, const CheckpointBondSinks& sinks) {
    h5::File file = h5::open_file(path, ErrorCode::InvalidResult);
    CheckpointData c;
    {
        const h5::Group root = file.root();
        h5::check_format(root, "dlsm-checkpoint", "dlsm checkpoint", kCheckpointFormatVersion);
        c.step = h5::read_attribute_int(root, "step");
        c.dt = h5::read_attribute_float(root, "dt");
        c.rank = static_cast<int>(h5::read_attribute_int(root, "rank"));
        c.nranks = static_cast<int>(h5::read_attribute_int(root, "nranks"));
        for (int k = 0; k < 3; ++k) {
            c.decomposition[k] = static_cast<int>(
                h5::read_attribute_int(root, std::string("decomposition_") + char('x' + k)));
        }
        c.model_fingerprint = h5::read_attribute_string(root, "model_fingerprint");
        c.broken_copies = h5::read_attribute_int(root, "broken_copies");
        c.contacts_built_step = h5::read_attribute_int(root, "contacts_built_step");
        c.id = h5::read_column<std::int64_t>(root, "id");
        const h5::ExpectedRows np{c.id.size(), "/id"};
        c.u = h5::read_rows<double, 3>(root, "u", np);
        c.v = h5::read_rows<double, 3>(root, "v", np);
        const h5::DatasetReader partners(root, "bond_partner", h5::Element::Int64, 0, std::nullopt);
        const h5::ExpectedRows nb{partners.rows(), "/bond_partner"};
        const std::size_t step = sinks.chunk_rows;
        h5::read_whole_or_chunked(partners, c.bond_partner, sinks.partner, c, step);
        h5::read_whole_or_chunked(h5::DatasetReader(root, "bond_state", h5::Element::Int32, 0, nb),
                                  c.bond_state, sinks.state, c, step);
        h5::read_whole_or_chunked(h5::DatasetReader(root, "damage_n", h5::Element::Float64, 0, nb),
                                  c.damage_n, sinks.damage_n, c, step);
        h5::read_whole_or_chunked(h5::DatasetReader(root, "damage_s", h5::Element::Float64, 0, nb),
                                  c.damage_s, sinks.damage_s, c, step);
        c.bond_slip = h5::read_rows<double, 3>(root, "bond_slip");
        c.contact_offset = h5::read_column<std::int64_t>(root, "contact_offset");
        c.contact_partner = h5::read_column<std::int64_t>(root, "contact_partner");
        const h5::ExpectedRows nc{c.contact_partner.size(), "/contact_partner"};
        c.contact_image = h5::read_rows<std::int32_t, 3>(root, "contact_image", nc);
        c.contact_slip = h5::read_rows<double, 3>(root, "contact_slip");
        c.contact_u_at_build = h5::read_rows<double, 3>(root, "contact_u_at_build");
    }
    file.close();
    return c;
}

void write_checkpoint_index(const fs::path& results_dir, const CheckpointIndex& index) {
    nlohmann::json j;
    j["format"] = "dlsm-checkpoint-index";
    j["version"] = kCheckpointFormatVersion;
    j["step"] = index.step;
    j["nranks"] = index.nranks;
    j["decomposition"] = index.decomposition;
    j["dt"] = index.dt;
    j["model_fingerprint"] = index.model_fingerprint;
    j["files"] = nlohmann::json::array();
    for (const auto& f : index.files) {
        j["files"].push_back({{"name", f.name}, {"size", f.size}, {"sha256", f.sha256}});
    }
    write_file_atomic(results_dir / kCheckpointIndex, j.dump(2) + "\n");
}

CheckpointIndex read_checkpoint_index(const fs::path& results_dir) {
    const fs::path path = results_dir / kCheckpointIndex;
    std::ifstream in(path);
    if (!in)
        throw Error(ErrorCode::Io, path.string() + ": no checkpoint to restart from");
    std::stringstream text;
    text << in.rdbuf();
    CheckpointIndex index;
    try {
        const auto j = nlohmann::json::parse(text.str());
        if (j.at("format") != "dlsm-checkpoint-index") {
            throw Error(ErrorCode::InvalidResult, path.string() + ": not a checkpoint index");
        }
        index.step = j.at("step").get<std::int64_t>();
        index.nranks = j.at("nranks").get<int>();
        index.decomposition = j.at("decomposition").get<std::array<int, 3>>();
        index.dt = j.at("dt").get<double>();
        index.model_fingerprint = j.at("model_fingerprint").get<std::string>();
        for (const auto& f : j.at("files")) {
            index.files.push_back({f.at("name").get<std::string>(),
                                   f.at("size").get<std::int64_t>(),
                                   f.at("sha256").get<std::string>()});
        }
    } catch (const nlohmann::json::exception& e) {
        throw Error(ErrorCode::InvalidResult,
                    path.string() + ": invalid checkpoint index: " + e.what());
    }
    if (index.files.size() != std::size_t(index.nranks)) {
        throw Error(ErrorCode::InvalidResult,
                    path.string() + ": lists " + std::to_string(index.files.size()) +
                        " files for " + std::to_string(index.nranks) + " ranks");
    }
    for (const auto& f : index.files) {
        const fs::path p = results_dir / f.name;
        std::error_code ec;
        const auto size = fs::file_size(p, ec);
        if (ec) {
            throw Error(ErrorCode::InvalidResult, p.string() + ": checkpoint file is missing");
        }
        if (std::int64_t(size) != f.size) {
            throw Error(ErrorCode::InvalidResult,
                        p.string() + ": checkpoint file is truncated or altered (" +
                            std::to_string(size) + " bytes, expected " + std::to_string(f.size) +
                            ")");
        }
        if (sha256_file(p) != f.sha256) {
            throw Error(ErrorCode::InvalidResult,
                        p.string() + ": checkpoint file is corrupt (SHA-256 mismatch)");
        }
    }
    return index;
}

} // namespace dlsm
