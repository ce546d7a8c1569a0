// Fuzz target: the strict JSON text reader of model.json, config::parse_json_text
// (common/src/config_reader.cpp): nesting bounded by kMaxConfigDepth, duplicate keys refused
// with their path, malformed text and out-of-range numbers reported as ConfigError; then the
// generic value readers (read_number, read_integer, read_numbers, ...) on the top-level members.
//
// Input: JSON text (at most kMaxConfigBytes, the model.json size cap).
//
// Properties beyond "no crash": a refusal is a ConfigError (never another exception), its
// message bounded (kMaxErrorMessageBytes); text accepted is what nlohmann reads too, and has no
// duplicate keys (nlohmann keeps the last: the sizes differ).
#include <cstdint>
#include <string>

#include <nlohmann/json.hpp>

#include "config_reader.hpp"
#include "dlsm/base/error.hpp"
#include "fuzz_support.hpp"

namespace {

using nlohmann::json;
namespace config = dlsm::config;

void check_refusal(const dlsm::ConfigError& e) {
    const std::size_t n = std::string_view(e.what()).size();
    FUZZ_CHECK(n <= dlsm::fuzz::kMaxErrorMessageBytes,
               "ConfigError of " + std::to_string(n) + " bytes");
}

template <class F> void refused_or_ok(F&& f) {
    try {
        f();
    } catch (const dlsm::ConfigError& e) {
        check_refusal(e);
    }
}

constexpr std::array<std::string_view, 3> kNames{"a", "b", "cd"};

void read_members(const json& value) {
    if (!value.is_object())
        return;
    refused_or_ok([&] {
        const config::ObjectReader r(value, "");
        refused_or_ok([&] { r.allow({"a", "b", "format"}); });
        int n = 0;
        for (const auto& item : value.items()) {
            if (++n > 16)
                break;
            const std::string& key = item.key();
            const json& member = item.value();
            const std::string path = r.path_of(key);
            refused_or_ok(
                [&] { (void)config::read_number(member, path, config::Range::above(0), "m"); });
            refused_or_ok([&] {
                (void)config::read_number(member, path, config::Range::closed_open(0, 1), "");
            });
            refused_or_ok([&] { (void)config::read_integer(member, path, 1); });
            refused_or_ok([&] { (void)config::read_string(member, path); });
            refused_or_ok([&] { (void)config::read_bool(member, path); });
            refused_or_ok([&] { (void)config::read_numbers(member, path, 3, "m"); });
            refused_or_ok([&] { (void)config::read_numbers(member, path, 0, ""); });
            refused_or_ok([&] { (void)config::read_bools(member, path, 3); });
            refused_or_ok([&] { (void)config::read_choice_index(member, path, kNames); });
            refused_or_ok([&] { (void)config::read_choice_list_index(member, path, kNames); });
            refused_or_ok([&] { (void)r.vec3(key, "m"); });
            refused_or_ok([&] { (void)r.object(key); });
            refused_or_ok([&] { (void)r.array(key); });
        }
    });
}

} // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    if (size > dlsm::kMaxConfigBytes)
        return 0;
    const std::string text(dlsm::fuzz::as_text(data, size));
    json value;
    try {
        value = config::parse_json_text(text);
    } catch (const dlsm::ConfigError& e) {
        check_refusal(e);
        return 0;
    }
    const json plain = json::parse(text, nullptr, false);
    FUZZ_CHECK(!plain.is_discarded(), "parse_json_text accepted text nlohmann refuses");
    FUZZ_CHECK(plain == value, "parse_json_text read another value than nlohmann");
    read_members(value);
    return 0;
}
