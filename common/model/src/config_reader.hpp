#pragma once
// Reading model.json values together with their JSON path (private to dlsm_model).
//
// Every reader checks the JSON type, finiteness and the allowed range of one value and, on
// failure, throws dlsm::ConfigError(path, message) where the message shows the value as written
// and what is allowed, with its unit. Paths use dots and [index]: "materials[1].poisson_ratio";
// the root is "".

#include <array>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

#include "dlsm/base/error.hpp"
#include "dlsm/model/model_config.hpp"

namespace dlsm::config {

// Path of member `key` of the value at `path` ("key" at the root).
std::string join(const std::string& path, std::string_view key);
// Path of element `i` of the array at `path`.
std::string index(const std::string& path, std::size_t i);
// The value as written (compact JSON, shortened to about 80 characters).
std::string show(const nlohmann::json& value);
// Shortest text that reads back as the same double.
std::string show(double value);
// "\"a\", \"b\", \"c\"".
std::string quoted_list(std::span<const std::string_view> names);

[[noreturn]] void fail(const std::string& path, const std::string& message);

// The allowed values of a number: an interval whose ends may be open or closed, infinite, or
// named after the field they come from (then described as "> spacing = 0.002").
struct Range {
    double lo = -kInfinity;
    double hi = kInfinity;
    bool lo_closed = false;
    bool hi_closed = false;
    std::string lo_name;
    std::string hi_name;

    static Range above(double lo, std::string name = {}) {
        return {lo, kInfinity, false, false, std::move(name), {}};
    }
    static Range at_least(double lo, std::string name = {}) {
        return {lo, kInfinity, true, false, std::move(name), {}};
    }
    static Range open(double lo, double hi, std::string lo_name = {}) {
        return {lo, hi, false, false, std::move(lo_name), {}};
    }
    static Range closed(double lo, double hi) { return {lo, hi, true, true, {}, {}}; }
    static Range closed_open(double lo, double hi) { return {lo, hi, true, false, {}, {}}; }
    static Range open_closed(double lo, double hi) { return {lo, hi, false, true, {}, {}}; }

    bool contains(double x) const;
    std::string describe() const; // "> 0", "in [0, 1)", "> delta1 = 0.2 and < 1"
};

// A name of an enumeration value as written in model.json.
template <class E> struct Choice {
    std::string_view name;
    E value;
};

// Free readers of a single value. `unit` is "" for dimensionless quantities.
double read_number(const nlohmann::json& v, const std::string& path, const Range& range,
                   std::string_view unit);
std::int64_t read_integer(const nlohmann::json& v, const std::string& path, std::int64_t min);
std::string read_string(const nlohmann::json& v, const std::string& path);
bool read_bool(const nlohmann::json& v, const std::string& path);
// An array of exactly `count` numbers, or of at least one number when `count` is 0.
std::vector<double> read_numbers(const nlohmann::json& v, const std::string& path,
                                 std::size_t count, std::string_view unit);
std::vector<bool> read_bools(const nlohmann::json& v, const std::string& path, std::size_t count);
// Index into `names` of the string `v`.
std::size_t read_choice_index(const nlohmann::json& v, const std::string& path,
                              std::span<const std::string_view> names);
// Indices into `names` of a non-empty array of distinct names, in the order written.
std::vector<std::size_t> read_choice_list_index(const nlohmann::json& v, const std::string& path,
                                                std::span<const std::string_view> names);

template <class E, std::size_t N>
std::array<std::string_view, N> names_of(const std::array<Choice<E>, N>& choices) {
    std::array<std::string_view, N> names;
    for (std::size_t i = 0; i < N; ++i)
        names[i] = choices[i].name;
    return names;
}

template <class E, std::size_t N>
E read_choice(const nlohmann::json& v, const std::string& path,
              const std::array<Choice<E>, N>& choices) {
    return choices[read_choice_index(v, path, names_of(choices))].value;
}

template <class E, std::size_t N>
std::vector<E> read_choice_list(const nlohmann::json& v, const std::string& path,
                                const std::array<Choice<E>, N>& choices) {
    std::vector<E> values;
    for (std::size_t i : read_choice_list_index(v, path, names_of(choices))) {
        values.push_back(choices[i].value);
    }
    return values;
}

// The name of `value` in `choices` (the value must be listed).
template <class E, std::size_t N>
std::string name_of(const std::array<Choice<E>, N>& choices, E value) {
    for (const Choice<E>& c : choices) {
        if (c.value == value)
            return std::string(c.name);
    }
    throw Error(ErrorCode::Internal, "model_config: enumeration value without a name");
}

// A JSON object at a path. Member readers come in three kinds: required (missing key:
// "<path>.<key>: is required"), optional (std::nullopt when absent) and with a default.
// The object refers to the JSON it was made from, which must outlive it.
class ObjectReader {
public:
    // Throws ConfigError(path, "... must be an object") unless `object` is an object.
    ObjectReader(const nlohmann::json& object, std::string path);

    const std::string& path() const { return path_; }
    std::string path_of(std::string_view key) const { return join(path_, key); }
    bool has(std::string_view key) const;

    // Refuses the first key (in key order) not in `allowed`, listing the allowed keys.
    void allow(const std::vector<std::string_view>& allowed) const;
    // As allow(), for an object whose keys depend on its type: a key of another type (listed in
    // `all_keys`) is refused as "not a parameter of <variant>", e.g. variant "a pressure
    // boundary".
    void allow(const std::vector<std::string_view>& allowed,
               const std::vector<std::string_view>& all_keys, std::string_view variant) const;

    [[noreturn]] void fail(std::string_view key, const std::string& message) const;

    const nlohmann::json& required(std::string_view key) const;
    const nlohmann::json* optional(std::string_view key) const; // nullptr when absent

    double number(std::string_view key, const Range& range, std::string_view unit) const;
    std::optional<double> optional_number(std::string_view key, const Range& range,
                                          std::string_view unit) const;
    double number_or(std::string_view key, double fallback, const Range& range,
                     std::string_view unit) const;
    std::int64_t integer(std::string_view key, std::int64_t min) const;
    std::int64_t integer_or(std::string_view key, std::int64_t fallback, std::int64_t min) const;
    std::string string(std::string_view key) const;
    std::string string_or(std::string_view key, std::string fallback) const;
    bool boolean_or(std::string_view key, bool fallback) const;
    Vec3 vec3(std::string_view key, std::string_view unit) const;
    std::optional<Vec3> optional_vec3(std::string_view key, std::string_view unit) const;
    Vec3 vec3_or(std::string_view key, const Vec3& fallback, std::string_view unit) const;
    ObjectReader object(std::string_view key) const;
    std::optional<ObjectReader> optional_object(std::string_view key) const;
    // An array member (of any length); nullptr when absent for optional_array.
    const nlohmann::json& array(std::string_view key) const;
    const nlohmann::json* optional_array(std::string_view key) const;

    template <class E, std::size_t N>
    E choice(std::string_view key, const std::array<Choice<E>, N>& choices) const {
        return read_choice(required(key), path_of(key), choices);
    }
    template <class E, std::size_t N>
    E choice_or(std::string_view key, E fallback, const std::array<Choice<E>, N>& choices) const {
        const nlohmann::json* v = optional(key);
        return v ? read_choice(*v, path_of(key), choices) : fallback;
    }

private:
    const nlohmann::json& json_;
    std::string path_;
};

// Parses JSON text, refusing nesting deeper than kMaxConfigDepth (path "") and duplicate keys
// (path of the key), and reporting malformed text as ConfigError("", "malformed JSON: ...")
// with nlohmann's line/column and byte position.
nlohmann::json parse_json_text(const std::string& text);

} // namespace dlsm::config
