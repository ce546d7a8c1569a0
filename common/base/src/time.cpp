#include "dlsm/base/time.hpp"

#include <chrono>
#include <cstdio>
#include <ctime>

namespace dlsm {

namespace {

// strftime's "%Y-%m-%dT%H:%M:%S" of `t` into buf; returns its length.
std::size_t format_utc(std::time_t t, char* buf, std::size_t size) {
    std::tm tm{};
    gmtime_r(&t, &tm);
    return std::strftime(buf, size, "%Y-%m-%dT%H:%M:%S", &tm);
}

} // namespace

std::int64_t unix_ms() {
    return std::chrono::duration_cast<std::chrono::milliseconds>(
               std::chrono::system_clock::now().time_since_epoch())
        .count();
}

std::string utc_iso_seconds(std::int64_t unix_s) {
    char buf[40];
    const std::size_t n = format_utc(std::time_t(unix_s), buf, sizeof buf);
    std::snprintf(buf + n, sizeof buf - n, "Z");
    return buf;
}

std::string utc_iso_millis(std::int64_t ms) {
    char buf[40];
    const std::size_t n = format_utc(std::time_t(ms / 1000), buf, sizeof buf);
    std::snprintf(buf + n, sizeof buf - n, ".%03dZ", int(ms % 1000));
    return buf;
}

std::string utc_now_seconds() {
    return utc_iso_seconds(std::int64_t(std::time(nullptr)));
}

std::string utc_now_millis() {
    return utc_iso_millis(unix_ms());
}

} // namespace dlsm
