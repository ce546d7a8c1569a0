// Partition and checkpoint files (common/partition.hpp, checkpoint.hpp): bond columns written
// from sources and read into sinks chunk by chunk — with chunks that split rows and particles
// anywhere — hold and return exactly what whole columns do.
#include <catch2/catch.hpp>

#include <numeric>

#include "../support/temp_dir.hpp"
#include "dlsm/model/partition.hpp"
#include "dlsm/results/checkpoint.hpp"

namespace {

dlsm::PartitionData sample() {
    dlsm::PartitionData p;
    p.model_fingerprint = "fp";
    const std::size_t n = 23;
    for (std::size_t i = 0; i < n; ++i) {
        p.id.push_back(std::int64_t(10 * i + 3));
        p.position.push_back({double(i), 0.5 * double(i), -1.0});
        p.volume.push_back(1e-9);
        p.radius.push_back(5e-4);
        p.material.push_back(0);
    }
    p.bond_offset.push_back(0);
    for (std::size_t i = 0; i < n; ++i) {
        const std::size_t copies = i % 5; // 0 .. 4 copies, some particles without bonds
        for (std::size_t c = 0; c < copies; ++c) {
            p.bond_partner.push_back(p.id[(i + c + 1) % n] + std::int64_t(c) * 3'000'000'000);
            p.bond_vector.push_back({0.1 * double(c), -0.2 * double(i), 1e-3});
            p.bond_material.push_back(std::int32_t((i + c) % 3));
        }
        p.bond_offset.push_back(std::int64_t(p.bond_partner.size()));
    }
    return p;
}

} // namespace

TEST_CASE("partition bond columns round-trip through sources and sinks in chunks", "[partition]") {
    TempDir tmp("partition");
    const dlsm::PartitionData whole = sample();
    REQUIRE(whole.bond_partner.size() > 20);
    for (std::size_t chunk :
         {std::size_t(1), std::size_t(3), std::size_t(7), std::size_t(1) << 20}) {
        INFO("chunk rows " << chunk);
        // Written from sources (the partners, vectors and materials left out of the data).
        dlsm::PartitionData cut = whole;
        cut.bond_partner.clear();
        cut.bond_vector.clear();
        cut.bond_material.clear();
        dlsm::BondSources sources;
        sources.chunk_rows = chunk;
        sources.partner = [&](std::size_t first, std::span<std::int64_t> out) {
            REQUIRE(out.size() <= chunk);
            for (std::size_t c = 0; c < out.size(); ++c)
                out[c] = whole.bond_partner[first + c];
        };
        sources.vector = [&](std::size_t first, std::span<dlsm::Vec3> out) {
            REQUIRE(out.size() <= chunk);
            for (std::size_t c = 0; c < out.size(); ++c)
                out[c] = whole.bond_vector[first + c];
        };
        sources.material = [&](std::size_t first, std::span<std::int32_t> out) {
            for (std::size_t c = 0; c < out.size(); ++c)
                out[c] = whole.bond_material[first + c];
        };
        const auto file = tmp.path / ("p" + std::to_string(chunk) + ".h5");
        dlsm::write_partition_h5(file, cut, sources);

        const dlsm::PartitionData plain = dlsm::read_partition_h5(file);
        CHECK(plain.id == whole.id);
        CHECK(plain.bond_offset == whole.bond_offset);
        CHECK(plain.bond_partner == whole.bond_partner);
        CHECK(plain.bond_vector == whole.bond_vector);
        CHECK(plain.bond_material == whole.bond_material);

        // Read into sinks: every row once, in order, with the particle columns already there.
        dlsm::BondSinks sinks;
        sinks.chunk_rows = chunk;
        std::vector<std::int64_t> partners;
        std::vector<dlsm::Vec3> vectors;
        std::vector<std::int32_t> materials;
        auto append = [&](auto& to) {
            return
                [&to, &whole, chunk](const dlsm::PartitionData& p, std::size_t first, auto rows) {
                    CHECK(p.id == whole.id);
                    CHECK(p.bond_offset == whole.bond_offset);
                    CHECK(first == to.size());
                    CHECK(rows.size() <= chunk);
                    to.insert(to.end(), rows.begin(), rows.end());
                };
        };
        sinks.partner = append(partners);
        sinks.vector = append(vectors);
        sinks.material = append(materials);
        const dlsm::PartitionData streamed = dlsm::read_partition_h5(file, sinks);
        CHECK(streamed.bond_partner.empty());
        CHECK(streamed.bond_vector.empty());
        CHECK(streamed.bond_material.empty());
        CHECK(partners == whole.bond_partner);
        CHECK(vectors == whole.bond_vector);
        CHECK(materials == whole.bond_material);
    }
}

TEST_CASE("checkpoint bond columns round-trip through sources and sinks in chunks",
          "[checkpoint]") {
    TempDir tmp("checkpoint");
    dlsm::CheckpointData whole;
    whole.model_fingerprint = "fp";
    for (int i = 0; i < 9; ++i) {
        whole.id.push_back(2 * i);
        whole.u.push_back({1e-6 * i, 0, -1e-7});
        whole.v.push_back({0, 1e-3 * i, 0});
    }
    for (int k = 0; k < 41; ++k) {
        whole.bond_partner.push_back(3'000'000'000LL * (k % 7));
        whole.bond_state.push_back(k % 3 == 0 ? 2 : 0);
        whole.damage_n.push_back(0.01 * k);
        whole.damage_s.push_back(k % 5 == 0 ? 0.5 : 0.0);
    }
    for (std::size_t chunk : {std::size_t(1), std::size_t(4), std::size_t(1) << 20}) {
        INFO("chunk rows " << chunk);
        dlsm::CheckpointData d = whole;
        d.bond_partner.clear();
        d.bond_state.clear();
        d.damage_n.clear();
        d.damage_s.clear();
        dlsm::CheckpointBondSources sources;
        sources.rows = whole.bond_partner.size();
        sources.chunk_rows = chunk;
        auto from = [chunk](const auto& column) {
            return [&column, chunk](std::size_t first, auto out) {
                REQUIRE(out.size() <= chunk);
                for (std::size_t c = 0; c < out.size(); ++c)
                    out[c] = column[first + c];
            };
        };
        sources.partner = from(whole.bond_partner);
        sources.state = from(whole.bond_state);
        sources.damage_n = from(whole.damage_n);
        sources.damage_s = from(whole.damage_s);
        const auto file = tmp.path / ("c" + std::to_string(chunk) + ".h5");
        dlsm::write_checkpoint_h5(file, d, &sources);

        const dlsm::CheckpointData plain = dlsm::read_checkpoint_h5(file);
        CHECK(plain.id == whole.id);
        CHECK(plain.u == whole.u);
        CHECK(plain.bond_partner == whole.bond_partner);
        CHECK(plain.bond_state == whole.bond_state);
        CHECK(plain.damage_n == whole.damage_n);
        CHECK(plain.damage_s == whole.damage_s);

        dlsm::CheckpointBondSinks sinks;
        sinks.chunk_rows = chunk;
        std::vector<std::int64_t> partners;
        std::vector<std::int32_t> states;
        std::vector<double> dn, ds;
        auto into = [&whole, chunk](auto& to) {
            return
                [&to, &whole, chunk](const dlsm::CheckpointData& c, std::size_t first, auto rows) {
                    CHECK(c.id == whole.id); // the particle columns come first
                    CHECK(first == to.size());
                    CHECK(rows.size() <= chunk);
                    to.insert(to.end(), rows.begin(), rows.end());
                };
        };
        sinks.partner = into(partners);
        sinks.state = into(states);
        sinks.damage_n = into(dn);
        sinks.damage_s = into(ds);
        const dlsm::CheckpointData streamed = dlsm::read_checkpoint_h5(file, sinks);
        CHECK(streamed.bond_partner.empty());
        CHECK(streamed.damage_s.empty());
        CHECK(partners == whole.bond_partner);
        CHECK(states == whole.bond_state);
        CHECK(dn == whole.damage_n);
        CHECK(ds == whole.damage_s);
    }
}
