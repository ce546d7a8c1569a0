#pragma once
// Shared by the libFuzzer targets of tests/fuzz (docs/FUZZING.md). Every target is a function
// LLVMFuzzerTestOneInput(data, size) that must return 0 for any input; a crash, a sanitizer
// report, a leak or a failed FUZZ_CHECK is a finding.
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

#include "dlsm/protocol/protocol.hpp"

namespace dlsm::fuzz {

// Frames of one multipart message in a fuzz input are separated by these 3 bytes (NUL never
// occurs in the JSON header, so a seed's frames stay apart; the .dict files hold the token).
inline constexpr std::string_view kFrameSeparator{"\0|\0", 3};

// The frames of `input`, at most `max_frames` of them (the rest is dropped, as the daemon's
// receiver stops storing frames after kMaxFrames + 1; the count still says "too many").
inline std::vector<std::string> split_frames(std::string_view input, std::size_t max_frames) {
    std::vector<std::string> frames;
    std::size_t start = 0;
    while (frames.size() < max_frames) {
        const std::size_t end = input.find(kFrameSeparator, start);
        frames.emplace_back(input.substr(start, end == std::string_view::npos ? end : end - start));
        if (end == std::string_view::npos)
            break;
        start = end + kFrameSeparator.size();
    }
    return frames;
}

inline std::string_view as_text(const std::uint8_t* data, std::size_t size) {
    return {reinterpret_cast<const char*>(data), size};
}

// A property of the code under test that does not hold: reported like a crash.
#define FUZZ_CHECK(cond, what)                                                                     \
    do {                                                                                           \
        if (!(cond)) {                                                                             \
            std::fprintf(stderr, "FUZZ_CHECK failed at %s:%d: %s: %s\n", __FILE__, __LINE__,       \
                         #cond, std::string(what).c_str());                                        \
            std::abort();                                                                          \
        }                                                                                          \
    } while (false)

// Longest error message a reader may produce (bytes): errors quote untrusted values shortened
// (a valid upload name, up to kMaxNameBytes = 1024, may be quoted whole),
// so that the error reply of any refused request fits in a header (kMaxHeaderBytes) with room.
inline constexpr std::size_t kMaxErrorMessageBytes = 2048;

// The input parsed as decode() parses a header frame: at most kMaxHeaderBytes, nesting at most
// kMaxJsonDepth; nullopt when it is not such a JSON text.
inline std::optional<nlohmann::json> parse_header_json(const std::uint8_t* data, std::size_t size) {
    if (size > protocol::kMaxHeaderBytes)
        return std::nullopt;
    bool too_deep = false;
    nlohmann::json j = nlohmann::json::parse(
        as_text(data, size),
        [&too_deep](int depth, nlohmann::json::parse_event_t, nlohmann::json&) {
            if (depth > protocol::kMaxJsonDepth)
                too_deep = true;
            return !too_deep;
        },
        false);
    if (too_deep || j.is_discarded())
        return std::nullopt;
    return j;
}

} // namespace dlsm::fuzz
