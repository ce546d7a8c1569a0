// Fuzz target: the particles.h5 reader read_particles_h5 (common/src/particles_h5.cpp over
// common/src/h5_util.cpp) and validate_model against the seed model's model.json
// (tests/fuzz/corpus/model_json/bar.json): what the daemon's validator does with every uploaded
// particles.h5.
//
// Input: the bytes of an HDF5 file. They are written to a file in /dev/shm (tmpfs: no disk
// I/O per run; $TMPDIR when /dev/shm is missing), named after the process, and opened with
// the project's reader, as the reader takes a path.
//
// Properties beyond "no crash": a refusal is a dlsm::Error (InvalidModel) with a bounded
// message (kMaxErrorMessageBytes); no other exception escapes.
#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>

#include "dlsm/base/error.hpp"
#include "dlsm/model/model_config.hpp"
#include "dlsm/model/model_data.hpp"
#include "fuzz_support.hpp"

namespace {

namespace fs = std::filesystem;

const fs::path& scratch_file() {
    static const fs::path path = [] {
        fs::path dir = "/dev/shm";
        if (!fs::is_directory(dir)) {
            const char* tmp = std::getenv("TMPDIR");
            dir = tmp && *tmp ? tmp : "/tmp";
        }
        return dir / ("dlsm-fuzz-particles-" + std::to_string(::getpid()) + ".h5");
    }();
    return path;
}

void remove_scratch() {
    std::error_code ec;
    fs::remove(scratch_file(), ec);
}

const dlsm::ModelConfig& seed_config() {
    static const dlsm::ModelConfig config = dlsm::load_model_config(DLSM_FUZZ_SEED_MODEL_JSON);
    return config;
}

} // namespace

extern "C" int LLVMFuzzerInitialize(int*, char***) {
    std::atexit(remove_scratch);
    (void)seed_config();
    return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    {
        std::FILE* f = std::fopen(scratch_file().c_str(), "wb");
        FUZZ_CHECK(f != nullptr, "cannot write " + scratch_file().string());
        FUZZ_CHECK(std::fwrite(data, 1, size, f) == size, "short write");
        std::fclose(f);
    }
    try {
        const dlsm::ModelData model = dlsm::read_particles_h5(scratch_file());
        dlsm::validate_model(seed_config(), model);
    } catch (const dlsm::Error& e) {
        FUZZ_CHECK(e.code() == dlsm::ErrorCode::InvalidModel || e.code() == dlsm::ErrorCode::Io,
                   e.what());
        const std::size_t n = std::string_view(e.what()).size();
        FUZZ_CHECK(n <= dlsm::fuzz::kMaxErrorMessageBytes,
                   "error message of " + std::to_string(n) + " bytes");
    }
    return 0;
}
