// Fuzz target: the model.json validator (common/src/model_config.cpp, parse_model_config_text)
// and, for a configuration it accepts, validate_model (common/src/model_data.cpp) against the
// particles of the seed model (tests/fuzz/corpus/particles_h5/bar.h5): the checks the daemon's
// validator runs on every uploaded model.
//
// Input: model.json text.
//
// Properties beyond "no crash": refusals are dlsm::Error (ConfigError for model.json) with a
// bounded message (kMaxErrorMessageBytes); an accepted configuration round-trips: to_json()
// is accepted again, as text too, and gives the same JSON (the contract of to_json).
#include <cstdint>
#include <string>

#include <nlohmann/json.hpp>

#include "dlsm/base/error.hpp"
#include "dlsm/model/model_config.hpp"
#include "dlsm/model/model_data.hpp"
#include "fuzz_support.hpp"

namespace {

void check_refusal(const dlsm::Error& e) {
    const std::size_t n = std::string_view(e.what()).size();
    FUZZ_CHECK(n <= dlsm::fuzz::kMaxErrorMessageBytes,
               "error message of " + std::to_string(n) + " bytes");
}

const dlsm::ModelData& seed_particles() {
    static const dlsm::ModelData data = dlsm::read_particles_h5(DLSM_FUZZ_SEED_PARTICLES);
    return data;
}

} // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    if (size > dlsm::kMaxConfigBytes + 1)
        return 0;
    const dlsm::ModelData& particles = seed_particles();
    dlsm::ModelConfig config;
    try {
        config = dlsm::parse_model_config_text(std::string(dlsm::fuzz::as_text(data, size)));
    } catch (const dlsm::Error& e) {
        FUZZ_CHECK(e.code() == dlsm::ErrorCode::InvalidConfig, e.what());
        check_refusal(e);
        return 0;
    }
    const nlohmann::json canonical = dlsm::to_json(config);
    try {
        const dlsm::ModelConfig again = dlsm::parse_model_config(canonical);
        FUZZ_CHECK(dlsm::to_json(again) == canonical, "to_json(parse(to_json(c))) != to_json(c)");
        const dlsm::ModelConfig text = dlsm::parse_model_config_text(canonical.dump(2));
        FUZZ_CHECK(dlsm::to_json(text) == canonical, "the canonical text reads back differently");
    } catch (const dlsm::Error& e) {
        FUZZ_CHECK(false, std::string("to_json(c) of an accepted c is refused: ") + e.what());
    }
    try {
        dlsm::validate_model(config, particles);
    } catch (const dlsm::Error& e) {
        FUZZ_CHECK(e.code() == dlsm::ErrorCode::InvalidModel ||
                       e.code() == dlsm::ErrorCode::InvalidConfig,
                   e.what());
        check_refusal(e);
    }
    return 0;
}
