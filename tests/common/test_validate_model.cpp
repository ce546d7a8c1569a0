// validate_model: one test per check of its contract (model_data.hpp), and the model folder
// (load_model / save_model).
#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <numeric>
#include <random>
#include <string>
#include <vector>

#include <catch2/catch.hpp>
#include <nlohmann/json.hpp>

#include "../support/expect_error.hpp"
#include "../support/temp_dir.hpp"
#include "dlsm/base/atomic_file.hpp"
#include "dlsm/base/error.hpp"
#include "dlsm/model/model_config.hpp"
#include "dlsm/model/model_data.hpp"
#include "dlsm/results/result_files.hpp"

namespace fs = std::filesystem;
using Catch::Matchers::Contains;
using dlsm::Error;
using dlsm::ErrorCode;
using dlsm::ModelConfig;
using dlsm::ModelData;

namespace {

std::string invalid(const ModelConfig& config, const ModelData& data) {
    return error_of([&] { dlsm::validate_model(config, data); }, ErrorCode::InvalidModel);
}

// An n×n×n simple cubic block of spacing 1 m (ids 0..n³−1, x fastest) with its 6 face bonds
// per particle, each once with a < b, sorted. Materials alternate 0/1 along x.
ModelData block(int n) {
    ModelData d;
    auto id_of = [n](int i, int j, int k) { return (std::int64_t(k) * n + j) * n + i; };
    for (int k = 0; k < n; ++k) {
        for (int j = 0; j < n; ++j) {
            for (int i = 0; i < n; ++i) {
                d.particles.id.push_back(id_of(i, j, k));
                d.particles.position.push_back({double(i), double(j), double(k)});
                d.particles.volume.push_back(1.0);
                d.particles.radius.push_back(0.5);
                d.particles.material.push_back(i % 2);
            }
        }
    }
    for (int k = 0; k < n; ++k) {
        for (int j = 0; j < n; ++j) {
            for (int i = 0; i < n; ++i) {
                const std::int64_t a = id_of(i, j, k);
                if (i + 1 < n)
                    d.bonds.pairs.push_back({a, id_of(i + 1, j, k)});
                if (j + 1 < n)
                    d.bonds.pairs.push_back({a, id_of(i, j + 1, k)});
                if (k + 1 < n)
                    d.bonds.pairs.push_back({a, id_of(i, j, k + 1)});
            }
        }
    }
    d.bonds.material.assign(d.bonds.size(), 0);
    return d;
}

// Ids 7, 17, 27, ... instead of 0, 1, 2, ... (the general, not dense, id path).
ModelData sparse(ModelData d) {
    for (auto& id : d.particles.id)
        id = id * 10 + 7;
    for (auto& p : d.bonds.pairs) {
        p[0] = p[0] * 10 + 7;
        p[1] = p[1] * 10 + 7;
    }
    return d;
}

dlsm::MaterialConfig material(const std::string& name) {
    dlsm::MaterialConfig m;
    m.name = name;
    m.youngs_modulus = 50e9;
    m.poisson_ratio = 0.2;
    m.density = 2700;
    return m;
}

dlsm::Region box(dlsm::Vec3 min, dlsm::Vec3 max) {
    dlsm::Region r;
    r.shape = dlsm::RegionShape::Box;
    r.min = min;
    r.max = max;
    return r;
}

ModelConfig config_for_block(int n) {
    ModelConfig c;
    c.name = "block";
    c.lattice.spacing = 1.0;
    c.materials = {material("rock"), material("joint")};
    dlsm::BoundaryConfig bottom;
    bottom.name = "bottom";
    bottom.region.shape = dlsm::RegionShape::Face;
    bottom.region.axis = 2;
    bottom.region.side = -1;
    dlsm::BoundaryConfig top;
    top.name = "top";
    top.type = dlsm::BoundaryType::Velocity;
    top.region = box({0, 0, n - 1.0}, {n - 1.0, n - 1.0, n - 1.0});
    top.components = {false, false, true};
    top.velocity = {0, 0, -0.1};
    c.boundaries = {bottom, top};
    dlsm::InitialCondition ic;
    ic.region.shape = dlsm::RegionShape::Sphere;
    ic.region.center = {1, 1, 1};
    ic.region.radius = 0.5;
    ic.velocity = {1, 0, 0};
    c.initial = {ic};
    c.output.probes = {dlsm::ProbeConfig{"centre", {1, 1, 1}}};
    c.solver.steps = 100;
    return c;
}

// Period 3 m along x: the 3×3×3 block with bonds wrapping from x = 2 to x = 0.
ModelData periodic_block() {
    ModelData d = block(3);
    for (std::int64_t k = 0; k < 3; ++k) {
        for (std::int64_t j = 0; j < 3; ++j) {
            d.bonds.pairs.push_back({(k * 3 + j) * 3 + 0, (k * 3 + j) * 3 + 2});
            d.bonds.material.push_back(0);
        }
    }
    return d;
}

ModelConfig periodic_config() {
    ModelConfig c = config_for_block(3);
    c.domain.periodic = {true, false, false};
    c.domain.box_min = dlsm::Vec3{-0.5, -0.5, -0.5};
    c.domain.box_max = dlsm::Vec3{2.5, 2.5, 2.5};
    return c;
}

} // namespace

TEST_CASE("validate_model accepts a consistent model", "[validate_model]") {
    const ModelConfig c = config_for_block(3);
    CHECK_NOTHROW(dlsm::validate_model(c, block(3)));
    CHECK_NOTHROW(dlsm::validate_model(c, sparse(block(3))));
    // Rows in any order.
    ModelData d = block(3);
    std::reverse(d.particles.id.begin(), d.particles.id.end());
    std::reverse(d.particles.position.begin(), d.particles.position.end());
    std::reverse(d.bonds.pairs.begin(), d.bonds.pairs.end());
    CHECK_NOTHROW(dlsm::validate_model(c, d));
}

TEST_CASE("validate_model: arrays of one group have one length", "[validate_model]") {
    ModelData d = block(3);
    SECTION("particles") {
        d.particles.volume.pop_back();
        CHECK_THAT(invalid(config_for_block(3), d),
                   Contains("/particles/volume has 26 rows, /particles/id has 27"));
    }
    SECTION("bonds") {
        d.bonds.material.push_back(0);
        CHECK_THAT(invalid(config_for_block(3), d), Contains("/bonds/material has"));
    }
}

TEST_CASE("validate_model: ids are >= 0", "[validate_model]") {
    ModelData d = block(3);
    d.particles.id[4] = -3;
    CHECK_THAT(invalid(config_for_block(3), d),
               Contains("particles.h5: /particles/id[4] = -3 is negative"));
}

TEST_CASE("validate_model: ids are unique", "[validate_model]") {
    SECTION("dense ids") {
        ModelData d = block(3);
        d.particles.id[9] = 2;
        CHECK_THAT(invalid(config_for_block(3), d),
                   Contains("/particles/id: duplicate id 2 at rows 2 and 9"));
    }
    SECTION("sparse ids") {
        ModelData d = sparse(block(3));
        d.particles.id[20] = d.particles.id[5];
        CHECK_THAT(invalid(config_for_block(3), d),
                   Contains("/particles/id: duplicate id 57 at rows 5 and 20"));
    }
}

TEST_CASE("validate_model: positions are finite", "[validate_model]") {
    ModelData d = block(3);
    d.particles.position[6][1] = std::numeric_limits<double>::quiet_NaN();
    CHECK_THAT(invalid(config_for_block(3), d),
               Contains("/particles/position[6] = (0, nan, 0)") && Contains("not finite"));
    d.particles.position[6][1] = std::numeric_limits<double>::infinity();
    CHECK_THAT(invalid(config_for_block(3), d), Contains("/particles/position[6] = (0, inf, 0)"));
}

TEST_CASE("validate_model: volumes are > 0", "[validate_model]") {
    ModelData d = block(3);
    d.particles.volume[3] = 0;
    CHECK_THAT(invalid(config_for_block(3), d), Contains("/particles/volume[3] = 0"));
    d.particles.volume[3] = std::numeric_limits<double>::quiet_NaN();
    CHECK_THAT(invalid(config_for_block(3), d), Contains("/particles/volume[3] = nan"));
}

TEST_CASE("validate_model: radii are > 0", "[validate_model]") {
    ModelData d = block(3);
    d.particles.radius[11] = -0.5;
    CHECK_THAT(invalid(config_for_block(3), d), Contains("/particles/radius[11] = -0.5"));
}

TEST_CASE("validate_model: particle materials are in range", "[validate_model]") {
    ModelData d = block(3);
    d.particles.material[3] = 7;
    CHECK_THAT(invalid(config_for_block(3), d),
               Contains("particles.h5: /particles/material[3] = 7 is out of range: model.json "
                        "defines 2 materials"));
    d.particles.material[3] = -1;
    CHECK_THAT(invalid(config_for_block(3), d), Contains("/particles/material[3] = -1"));
}

TEST_CASE("validate_model: bond ids exist", "[validate_model]") {
    SECTION("dense ids") {
        ModelData d = block(3);
        d.bonds.pairs[9] = {3, 27};
        CHECK_THAT(invalid(config_for_block(3), d),
                   Contains("particles.h5: /bonds/pairs[9] = (3, 27) refers to particle id 27, "
                            "which does not exist"));
    }
    SECTION("sparse ids") {
        ModelData d = sparse(block(3));
        d.bonds.pairs[9] = {7, 12};
        CHECK_THAT(invalid(config_for_block(3), d),
                   Contains("/bonds/pairs[9] = (7, 12) refers to particle id 12, which does not "
                            "exist"));
    }
}

TEST_CASE("validate_model: no self-bonds", "[validate_model]") {
    ModelData d = block(3);
    d.bonds.pairs[17] = {4, 4};
    CHECK_THAT(invalid(config_for_block(3), d),
               Contains("particles.h5: /bonds/pairs[17] = (4, 4) is a self-bond"));
}

TEST_CASE("validate_model: bond pairs are ordered (a < b)", "[validate_model]") {
    ModelData d = block(3);
    std::swap(d.bonds.pairs[5][0], d.bonds.pairs[5][1]);
    const auto p = d.bonds.pairs[5];
    CHECK_THAT(invalid(config_for_block(3), d),
               Contains("/bonds/pairs[5] = (" + std::to_string(p[0]) + ", " + std::to_string(p[1]) +
                        ") is not ordered"));
}

TEST_CASE("validate_model: no duplicate bonds", "[validate_model]") {
    SECTION("dense ids") {
        ModelData d = block(3);
        d.bonds.pairs[2] = {3, 4};
        d.bonds.pairs[5] = {3, 4};
        d.bonds.pairs[40] = {3, 4};
        CHECK_THAT(invalid(config_for_block(3), d),
                   Contains("particles.h5: /bonds/pairs: duplicate bond (3, 4) at rows 2 and 5"));
    }
    SECTION("sparse ids, rows in any order") {
        ModelData d = sparse(block(3));
        std::reverse(d.bonds.pairs.begin(), d.bonds.pairs.end());
        d.bonds.pairs[30] = d.bonds.pairs[12];
        const auto p = d.bonds.pairs[12];
        CHECK_THAT(invalid(config_for_block(3), d),
                   Contains("duplicate bond (" + std::to_string(p[0]) + ", " +
                            std::to_string(p[1]) + ") at rows 12 and 30"));
    }
}

TEST_CASE("validate_model: bond materials are in range", "[validate_model]") {
    ModelData d = block(3);
    d.bonds.material[8] = 2;
    CHECK_THAT(invalid(config_for_block(3), d),
               Contains("/bonds/material[8] = 2 is out of range: model.json defines 2 materials"));
}

TEST_CASE("validate_model: a periodic box contains the particles", "[validate_model]") {
    const ModelConfig c = periodic_config();
    CHECK_NOTHROW(dlsm::validate_model(c, periodic_block()));
    ModelData d = periodic_block();
    SECTION("below box_min") {
        d.particles.position[3][0] = -0.6;
        CHECK_THAT(invalid(c, d), Contains("/particles/position[3] = (-0.6, 1, 0) is outside "
                                           "the periodic box [-0.5, 2.5) along x"));
    }
    SECTION("at box_max (the box is half-open)") {
        d.particles.position[5][0] = 2.5;
        CHECK_THAT(invalid(c, d), Contains("/particles/position[5] = (2.5, 1, 0) is outside"));
    }
    SECTION("non-periodic directions are unbounded") {
        d.bonds = {};
        d.particles.position[5][1] = 100;
        CHECK_NOTHROW(dlsm::validate_model(c, d));
    }
}

TEST_CASE("validate_model: periodic bonds are shorter than half a period", "[validate_model]") {
    ModelConfig c = periodic_config();
    SECTION("a period of two cells makes the x bonds ambiguous") {
        c.domain.box_max = dlsm::Vec3{1.5, 2.5, 2.5};
        ModelData d = block(3);
        // Keep the particles with x < 1.5 (x = 0 and 1) and the bonds between them.
        ModelData kept;
        for (std::size_t k = 0; k < d.particles.size(); ++k) {
            if (d.particles.position[k][0] > 1.5)
                continue;
            kept.particles.id.push_back(d.particles.id[k]);
            kept.particles.position.push_back(d.particles.position[k]);
            kept.particles.volume.push_back(1);
            kept.particles.radius.push_back(0.5);
            kept.particles.material.push_back(0);
        }
        for (const auto& p : d.bonds.pairs) {
            if (p[0] % 3 == 2 || p[1] % 3 == 2)
                continue;
            kept.bonds.pairs.push_back(p);
            kept.bonds.material.push_back(0);
        }
        CHECK_THAT(invalid(c, kept),
                   Contains("/bonds/pairs[0] = (0, 1) has length 1 m after the minimum image, "
                            "not shorter than half the period along x (2 m)"));
    }
    SECTION("a bond spanning the box") {
        ModelData d = periodic_block();
        d.bonds.pairs.push_back({0, 14}); // (0,0,0)–(2,1,1): image (−1,1,1), length √3 > 1.5
        d.bonds.material.push_back(0);
        CHECK_THAT(invalid(c, d), Contains("/bonds/pairs[" + std::to_string(d.bonds.size() - 1) +
                                           "] = (0, 14) has length 1.73"));
    }
    SECTION("without periodicity the same bond is accepted") {
        c.domain.periodic = {false, false, false};
        ModelData d = periodic_block();
        d.bonds.pairs.push_back({0, 14});
        d.bonds.material.push_back(0);
        CHECK_NOTHROW(dlsm::validate_model(c, d));
    }
}

TEST_CASE("validate_model: a periodic domain needs its box", "[validate_model]") {
    ModelConfig c = periodic_config();
    c.domain.box_max.reset();
    CHECK_THAT(invalid(c, periodic_block()), Contains("box_min and box_max"));
}

TEST_CASE("validate_model: every boundary selects a particle", "[validate_model]") {
    ModelConfig c = config_for_block(3);
    c.boundaries[1].region = box({0, 0, 2.5}, {2, 2, 3});
    CHECK_THAT(invalid(c, block(3)),
               Contains("boundaries[1] (\"top\") selects no particle (region box min (0, 0, 2.5) "
                        "max (2, 2, 3)"));
}

TEST_CASE("validate_model: every initial condition selects a particle", "[validate_model]") {
    ModelConfig c = config_for_block(3);
    c.initial[0].region.center = {1.5, 1.5, 1.5};
    c.initial[0].region.radius = 0.4;
    CHECK_THAT(invalid(c, block(3)),
               Contains("initial[0] selects no particle (region sphere center (1.5, 1.5, 1.5) "
                        "radius 0.4"));
}

TEST_CASE("validate_model: every probe selects a particle", "[validate_model]") {
    ModelConfig c = config_for_block(3);
    c.boundaries.clear();
    c.initial.clear();
    CHECK_NOTHROW(dlsm::validate_model(c, block(3)));
    SECTION("no particles") {
        CHECK_THAT(invalid(c, ModelData{}),
                   Contains("output.probes[0] (\"centre\") at (1, 1, 1) selects no particle"));
    }
    SECTION("position not finite") {
        c.output.probes[0].position[2] = std::numeric_limits<double>::infinity();
        CHECK_THAT(invalid(c, block(3)), Contains("output.probes[0] (\"centre\")"));
    }
}

TEST_CASE("validate_model handles a million particles quickly", "[validate_model][large]") {
    // 100³ particles with sparse shuffled ids and shuffled bond rows (the general paths).
    ModelData d = sparse(block(100));
    std::mt19937_64 rng(42);
    std::vector<std::size_t> perm(d.particles.size());
    std::iota(perm.begin(), perm.end(), std::size_t{0});
    std::shuffle(perm.begin(), perm.end(), rng);
    ModelData shuffled;
    for (const std::size_t k : perm) {
        shuffled.particles.id.push_back(d.particles.id[k]);
        shuffled.particles.position.push_back(d.particles.position[k]);
        shuffled.particles.volume.push_back(d.particles.volume[k]);
        shuffled.particles.radius.push_back(d.particles.radius[k]);
        shuffled.particles.material.push_back(d.particles.material[k]);
    }
    shuffled.bonds = d.bonds;
    std::shuffle(shuffled.bonds.pairs.begin(), shuffled.bonds.pairs.end(), rng);
    REQUIRE(shuffled.bonds.size() == 3 * 100 * 100 * 99);
    const ModelConfig c = config_for_block(100);

    const auto start = std::chrono::steady_clock::now();
    CHECK_NOTHROW(dlsm::validate_model(c, shuffled));
    const double seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    CHECK(seconds < 20.0);

    shuffled.bonds.pairs.back() = shuffled.bonds.pairs.front();
    CHECK_THAT(invalid(c, shuffled),
               Contains("at rows 0 and " + std::to_string(shuffled.bonds.size() - 1)));
}

// ---------------------------------------------------------------------------------------------
// Model folder

TEST_CASE("save_model and load_model round trip a model folder", "[model]") {
    TempDir dir("validate");
    const ModelConfig c = config_for_block(3);
    const ModelData d = sparse(block(3));
    const fs::path folder = dir.path / "new" / "model";
    dlsm::save_model(folder, c, d);
    CHECK(fs::exists(folder / dlsm::kModelJson));
    CHECK(fs::exists(folder / dlsm::kParticlesH5));
    CHECK_FALSE(fs::exists(folder / "model.json.tmp"));
    CHECK_FALSE(fs::exists(folder / "particles.h5.tmp"));

    const dlsm::Model m = dlsm::load_model(folder);
    CHECK(m.dir == folder);
    CHECK(dlsm::to_json(m.config) == dlsm::to_json(c));
    CHECK(m.data.particles.id == d.particles.id);
    CHECK(m.data.particles.position == d.particles.position);
    CHECK(m.data.bonds.pairs == d.bonds.pairs);
    CHECK(m.data.bonds.material == d.bonds.material);
}

TEST_CASE("save_model validates before writing anything", "[model]") {
    TempDir dir("validate");
    ModelData d = block(3);
    d.bonds.pairs[17] = {4, 4};
    const fs::path folder = dir.path / "model";
    CHECK_THAT(error_of([&] { dlsm::save_model(folder, config_for_block(3), d); },
                        ErrorCode::InvalidModel),
               Contains("self-bond"));
    CHECK_FALSE(fs::exists(folder));
}

TEST_CASE("load_model prefixes config errors with the file name", "[model]") {
    TempDir dir("validate");
    const ModelConfig c = config_for_block(3);
    dlsm::save_model(dir.path, c, block(3));
    nlohmann::json j = dlsm::to_json(c);
    j["materials"][0]["density"] = -1.0;
    dlsm::write_file_atomic(dir.path / dlsm::kModelJson, j.dump(2));
    try {
        dlsm::load_model(dir.path);
        FAIL("no error");
    } catch (const dlsm::ConfigError& e) {
        CHECK(e.path() == "materials[0].density");
        CHECK(e.code() == ErrorCode::InvalidConfig);
        CHECK_THAT(std::string(e.what()), Catch::StartsWith("model.json: materials[0].density: "));
    }
}

TEST_CASE("load_model checks the data against the config", "[model]") {
    TempDir dir("validate");
    ModelConfig c = config_for_block(3);
    dlsm::save_model(dir.path, c, block(3));
    c.materials.pop_back(); // particles use material 1
    dlsm::write_file_atomic(dir.path / dlsm::kModelJson, dlsm::to_json(c).dump(2));
    CHECK_THAT(error_of([&] { dlsm::load_model(dir.path); }, ErrorCode::InvalidModel),
               Contains("/particles/material[1] = 1 is out of range: model.json defines 1 "
                        "materials"));
}

TEST_CASE("load_model reports a missing particles.h5", "[model]") {
    TempDir dir("validate");
    const ModelConfig c = config_for_block(3);
    dlsm::save_model(dir.path, c, block(3));
    fs::remove(dir.path / dlsm::kParticlesH5);
    CHECK_THAT(error_of([&] { dlsm::load_model(dir.path); }, ErrorCode::Io),
               Contains("particles.h5"));
}
