#pragma once
// SHA-256 (OpenSSL's libcrypto) for file manifests, checkpoints and model fingerprints.

#include <cstddef>
#include <filesystem>
#include <string>
#include <string_view>

namespace dlsm {

// Incremental SHA-256; hex() returns 64 lower-case hex digits and ends the computation.
class Sha256 {
public:
    Sha256();
    ~Sha256();
    Sha256(const Sha256&) = delete;
    Sha256& operator=(const Sha256&) = delete;
    void update(const void* data, std::size_t size);
    void update(std::string_view text) { update(text.data(), text.size()); }
    std::string hex();

private:
    void* ctx_;
};

std::string sha256_hex(std::string_view bytes);
// Error(Io) naming the file when it cannot be read.
std::string sha256_file(const std::filesystem::path& path);

} // namespace dlsm
