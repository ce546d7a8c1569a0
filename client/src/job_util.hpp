#pragma once
// Small pieces shared by the job commands: reconnection back-off, byte counts for humans, and
// the local files a submit serves to the daemon's chunk requests.

#include <chrono>
#include <cstdint>
#include <filesystem>
#include <map>
#include <string>

#include "job_progress.hpp"

namespace dlsm::client {

// Exponential back-off: 100 ms, 200 ms, … up to 5 s between reconnection attempts.
class Backoff {
public:
    void wait();
    void reset() { next_ = std::chrono::milliseconds(100); }

private:
    std::chrono::milliseconds next_{100};
};

// "1.5 MB", "312 kB", "17 B" (powers of 1000).
std::string human_bytes(std::int64_t bytes);

// The files a submit announced: only they are served, only within their announced sizes.
class LocalFiles {
public:
    explicit LocalFiles(std::map<std::string, std::filesystem::path> files)
        : files_(std::move(files)) {}
    ~LocalFiles();
    // Reads [offset, offset + length) of announced file `name` into `out`; false if `name` was
    // not announced or the range is not in the file. Throws Error(Io) when it cannot be read.
    bool read(const std::string& name, std::int64_t offset, std::int64_t length, std::string& out);

private:
    std::map<std::string, std::filesystem::path> files_;
    std::map<std::string, int> open_;
};

} // namespace dlsm::client
