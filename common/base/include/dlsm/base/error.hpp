#pragma once
// Error types shared by every part. Every error a user can cause carries a stable code (for
// scripts and the wire protocol) and a message that names the offending field and value.

#include <stdexcept>
#include <string>

namespace dlsm {

enum class ErrorCode {
    InvalidConfig, // model.json violates the schema (message names the JSON path)
    InvalidModel,  // particles.h5 violates the format or disagrees with model.json
    InvalidResult, // a result file is corrupt, foreign or inconsistent
    Io,            // a file could not be read or written
    Unstable,      // the requested parameters are outside the stable range
    Internal,      // a broken invariant: a bug, reported with context
};

const char* to_string(ErrorCode code);

class Error : public std::runtime_error {
public:
    Error(ErrorCode code, const std::string& message) : std::runtime_error(message), code_(code) {}
    ErrorCode code() const { return code_; }

private:
    ErrorCode code_;
};

// A model.json error: `path` is a JSON pointer-like path such as "materials[0].nu".
class ConfigError : public Error {
public:
    ConfigError(std::string path, const std::string& message)
        : Error(ErrorCode::InvalidConfig, path + ": " + message), path_(std::move(path)) {}
    const std::string& path() const { return path_; }

private:
    std::string path_;
};

} // namespace dlsm
