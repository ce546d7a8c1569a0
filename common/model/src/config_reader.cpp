#include "config_reader.hpp"

#include <charconv>
#include <cmath>
#include <limits>
#include <unordered_set>

#include "dlsm/base/untrusted_text.hpp"

namespace dlsm::config {

using nlohmann::json;

namespace {

constexpr std::size_t kShowChars = 80;

std::string unit_suffix(std::string_view unit) {
    return unit.empty() ? std::string() : " (" + std::string(unit) + ")";
}

std::string bound_text(double value, const std::string& name) {
    return name.empty() ? show(value) : name + " = " + show(value);
}

bool listed(const std::vector<std::string_view>& names, std::string_view name) {
    for (std::string_view n : names) {
        if (n == name)
            return true;
    }
    return false;
}

} // namespace

std::string join(const std::string& path, std::string_view key) {
    // Keys come from the model.json: a long one is shown shortened (messages stay short).
    const std::string shown = text::shortened(key, text::kShownKeyBytes);
    return path.empty() ? shown : path + "." + shown;
}

std::string index(const std::string& path, std::size_t i) {
    return path + "[" + std::to_string(i) + "]";
}

std::string show(const json& value) {
    std::string text = value.dump(-1, ' ', false, json::error_handler_t::replace);
    if (text.size() > kShowChars)
        text = text.substr(0, kShowChars - 3) + "...";
    return text;
}

std::string show(double value) {
    std::array<char, 64> buffer{};
    const auto result = std::to_chars(buffer.data(), buffer.data() + buffer.size(), value);
    return std::string(buffer.data(), result.ptr);
}

std::string quoted_list(std::span<const std::string_view> names) {
    std::string text;
    for (std::string_view name : names) {
        if (!text.empty())
            text += ", ";
        text += "\"" + std::string(name) + "\"";
    }
    return text;
}

void fail(const std::string& path, const std::string& message) {
    throw ConfigError(path, message);
}

// ---------------------------------------------------------------------------------------------
bool Range::contains(double x) const {
    const bool lo_ok = lo_closed ? x >= lo : x > lo;
    const bool hi_ok = hi_closed ? x <= hi : x < hi;
    return lo_ok && hi_ok;
}

std::string Range::describe() const {
    const bool has_lo = lo > -kInfinity;
    const bool has_hi = hi < kInfinity;
    if (has_lo && has_hi && lo_name.empty() && hi_name.empty()) {
        return std::string("in ") + (lo_closed ? "[" : "(") + show(lo) + ", " + show(hi) +
               (hi_closed ? "]" : ")");
    }
    std::string text;
    if (has_lo)
        text = (lo_closed ? ">= " : "> ") + bound_text(lo, lo_name);
    if (has_hi) {
        if (!text.empty())
            text += " and ";
        text += (hi_closed ? "<= " : "< ") + bound_text(hi, hi_name);
    }
    return text.empty() ? "a finite number" : text;
}

// ---------------------------------------------------------------------------------------------
double read_number(const json& v, const std::string& path, const Range& range,
                   std::string_view unit) {
    if (!v.is_number())
        fail(path, show(v) + " must be a number" + unit_suffix(unit));
    const double x = v.get<double>();
    if (!std::isfinite(x))
        fail(path, "is not a finite number (inf or NaN)");
    if (!range.contains(x)) {
        fail(path, show(v) + " is not allowed: must be " + range.describe() + unit_suffix(unit));
    }
    return x;
}

std::int64_t read_integer(const json& v, const std::string& path, std::int64_t min) {
    if (!v.is_number_integer())
        fail(path, show(v) + " must be an integer");
    if (v.is_number_unsigned() && v.get<std::uint64_t>() > static_cast<std::uint64_t>(INT64_MAX)) {
        fail(path, show(v) + " is not allowed: must be < 2^63");
    }
    const auto n = v.get<std::int64_t>();
    if (n < min)
        fail(path, show(v) + " is not allowed: must be >= " + std::to_string(min));
    return n;
}

std::string read_string(const json& v, const std::string& path) {
    if (!v.is_string())
        fail(path, show(v) + " must be a string");
    return v.get<std::string>();
}

bool read_bool(const json& v, const std::string& path) {
    if (!v.is_boolean())
        fail(path, show(v) + " must be true or false");
    return v.get<bool>();
}

std::vector<double> read_numbers(const json& v, const std::string& path, std::size_t count,
                                 std::string_view unit) {
    const std::string what =
        "must be an array of " + (count ? std::to_string(count) + " " : "") + "numbers";
    if (!v.is_array())
        fail(path, show(v) + " " + what + unit_suffix(unit));
    if (count != 0 && v.size() != count) {
        fail(path, show(v) + " has " + std::to_string(v.size()) + " entries: " + what +
                       unit_suffix(unit));
    }
    if (v.empty())
        fail(path, "[] is not allowed: must have at least 1 entry");
    std::vector<double> values;
    values.reserve(v.size());
    for (std::size_t i = 0; i < v.size(); ++i) {
        values.push_back(read_number(v[i], index(path, i), Range{}, unit));
    }
    return values;
}

std::vector<bool> read_bools(const json& v, const std::string& path, std::size_t count) {
    const std::string what = "must be an array of " + std::to_string(count) + " booleans";
    if (!v.is_array())
        fail(path, show(v) + " " + what);
    if (v.size() != count) {
        fail(path, show(v) + " has " + std::to_string(v.size()) + " entries: " + what);
    }
    std::vector<bool> values;
    for (std::size_t i = 0; i < v.size(); ++i)
        values.push_back(read_bool(v[i], index(path, i)));
    return values;
}

std::size_t read_choice_index(const json& v, const std::string& path,
                              std::span<const std::string_view> names) {
    if (!v.is_string())
        fail(path, show(v) + " must be a string, one of " + quoted_list(names));
    const auto& text = v.get_ref<const std::string&>();
    for (std::size_t i = 0; i < names.size(); ++i) {
        if (names[i] == text)
            return i;
    }
    fail(path, show(v) + " is not one of " + quoted_list(names));
}

std::vector<std::size_t> read_choice_list_index(const json& v, const std::string& path,
                                                std::span<const std::string_view> names) {
    if (!v.is_array()) {
        fail(path, show(v) + " must be an array of distinct names from " + quoted_list(names));
    }
    if (v.empty())
        fail(path, "[] is not allowed: must name at least one of " + quoted_list(names));
    std::vector<std::size_t> chosen;
    for (std::size_t i = 0; i < v.size(); ++i) {
        const std::size_t k = read_choice_index(v[i], index(path, i), names);
        for (std::size_t j = 0; j < chosen.size(); ++j) {
            if (chosen[j] == k) {
                fail(index(path, i), show(v[i]) + " is listed twice (also at " + index(path, j) +
                                         "): each name may appear once");
            }
        }
        chosen.push_back(k);
    }
    return chosen;
}

// ---------------------------------------------------------------------------------------------
ObjectReader::ObjectReader(const json& object, std::string path)
    : json_(object), path_(std::move(path)) {
    if (!json_.is_object())
        config::fail(path_, show(json_) + " must be an object");
}

bool ObjectReader::has(std::string_view key) const {
    return json_.contains(std::string(key));
}

void ObjectReader::allow(const std::vector<std::string_view>& allowed) const {
    allow(allowed, {}, {});
}

void ObjectReader::allow(const std::vector<std::string_view>& allowed,
                         const std::vector<std::string_view>& all_keys,
                         std::string_view variant) const {
    for (const auto& [key, value] : json_.items()) {
        if (listed(allowed, key))
            continue;
        const std::string allowed_text = "allowed keys: " + quoted_list(allowed);
        if (listed(all_keys, key)) {
            fail(key, "not a parameter of " + std::string(variant) + " (" + allowed_text + ")");
        }
        fail(key, "unknown key (" + allowed_text + ")");
    }
}

void ObjectReader::fail(std::string_view key, const std::string& message) const {
    config::fail(path_of(key), message);
}

const json& ObjectReader::required(std::string_view key) const {
    const json* v = optional(key);
    if (v == nullptr)
        fail(key, "is required");
    return *v;
}

const json* ObjectReader::optional(std::string_view key) const {
    const auto it = json_.find(std::string(key));
    return it == json_.end() ? nullptr : &*it;
}

double ObjectReader::number(std::string_view key, const Range& range, std::string_view unit) const {
    return read_number(required(key), path_of(key), range, unit);
}

std::optional<double> ObjectReader::optional_number(std::string_view key, const Range& range,
                                                    std::string_view unit) const {
    const json* v = optional(key);
    if (v == nullptr)
        return std::nullopt;
    return read_number(*v, path_of(key), range, unit);
}

double ObjectReader::number_or(std::string_view key, double fallback, const Range& range,
                               std::string_view unit) const {
    return optional_number(key, range, unit).value_or(fallback);
}

std::int64_t ObjectReader::integer(std::string_view key, std::int64_t min) const {
    return read_integer(required(key), path_of(key), min);
}

std::int64_t ObjectReader::integer_or(std::string_view key, std::int64_t fallback,
                                      std::int64_t min) const {
    const json* v = optional(key);
    return v ? read_integer(*v, path_of(key), min) : fallback;
}

std::string ObjectReader::string(std::string_view key) const {
    return read_string(required(key), path_of(key));
}

std::string ObjectReader::string_or(std::string_view key, std::string fallback) const {
    const json* v = optional(key);
    return v ? read_string(*v, path_of(key)) : std::move(fallback);
}

bool ObjectReader::boolean_or(std::string_view key, bool fallback) const {
    const json* v = optional(key);
    return v ? read_bool(*v, path_of(key)) : fallback;
}

Vec3 ObjectReader::vec3(std::string_view key, std::string_view unit) const {
    const std::vector<double> x = read_numbers(required(key), path_of(key), 3, unit);
    return {x[0], x[1], x[2]};
}

std::optional<Vec3> ObjectReader::optional_vec3(std::string_view key, std::string_view unit) const {
    if (!has(key))
        return std::nullopt;
    return vec3(key, unit);
}

Vec3 ObjectReader::vec3_or(std::string_view key, const Vec3& fallback,
                           std::string_view unit) const {
    return optional_vec3(key, unit).value_or(fallback);
}

ObjectReader ObjectReader::object(std::string_view key) const {
    return ObjectReader(required(key), path_of(key));
}

std::optional<ObjectReader> ObjectReader::optional_object(std::string_view key) const {
    if (!has(key))
        return std::nullopt;
    return object(key);
}

const json& ObjectReader::array(std::string_view key) const {
    const json& v = required(key);
    if (!v.is_array())
        fail(key, show(v) + " must be an array");
    return v;
}

const json* ObjectReader::optional_array(std::string_view key) const {
    return has(key) ? &array(key) : nullptr;
}

// ---------------------------------------------------------------------------------------------
namespace {

// nlohmann's exception text without its "[json.exception.<kind>.<id>] " prefix.
std::string without_prefix(const std::string& what) {
    const std::size_t end = what.find("] ");
    return end == std::string::npos ? what : what.substr(end + 2);
}

// Parser callback state: the open containers, to bound the depth and to name duplicate keys.
class TextGuard {
public:
    bool on_event(int depth, json::parse_event_t event, const json& parsed) {
        switch (event) {
        case json::parse_event_t::object_start:
        case json::parse_event_t::array_start:
            if (depth + 1 > kMaxConfigDepth) {
                fail("", "JSON nesting is deeper than the limit of " +
                             std::to_string(kMaxConfigDepth) + " levels");
            }
            frames_.push_back(Frame{event == json::parse_event_t::object_start, {}, 0, {}});
            break;
        case json::parse_event_t::key: {
            Frame& frame = frames_.back();
            frame.key = parsed.get<std::string>();
            if (!frame.keys.insert(frame.key).second) {
                fail(current_path(), "duplicate key: each key may appear once in an object");
            }
            break;
        }
        case json::parse_event_t::object_end:
        case json::parse_event_t::array_end:
            frames_.pop_back();
            end_element();
            break;
        case json::parse_event_t::value:
            end_element();
            break;
        }
        return true;
    }

    // Path of the value being parsed.
    std::string current_path() const {
        std::string path;
        for (const Frame& frame : frames_) {
            path = frame.is_object ? join(path, frame.key) : index(path, frame.element);
        }
        return path;
    }

private:
    struct Frame {
        bool is_object;
        std::string key;     // object: the member being parsed
        std::size_t element; // array: the element being parsed
        std::unordered_set<std::string> keys;
    };

    void end_element() {
        if (!frames_.empty() && !frames_.back().is_object)
            ++frames_.back().element;
    }

    std::vector<Frame> frames_;
};

} // namespace

json parse_json_text(const std::string& text) {
    TextGuard guard;
    const json::parser_callback_t callback = [&guard](int depth, json::parse_event_t event,
                                                      json& parsed) {
        return guard.on_event(depth, event, parsed);
    };
    try {
        return json::parse(text, callback);
    } catch (const json::parse_error& e) {
        // what() is "[json.exception.parse_error.101] parse error at line 2, column 5: ...".
        fail("", "malformed JSON: " + text::json_error_text(without_prefix(e.what())) + " (byte " +
                     std::to_string(e.byte) + ")");
    } catch (const json::out_of_range& e) {
        // nlohmann refuses numbers beyond the double range while reading them (id 406:
        // "number overflow parsing '1e400'"); the guard still points at that value.
        if (e.id != 406)
            throw;
        const std::string message = e.what();
        const std::size_t open = message.find('\'');
        const std::size_t close = message.rfind('\'');
        const std::string literal =
            open < close ? text::shortened(message.substr(open + 1, close - open - 1), 40)
                         : std::string("the number");
        fail(guard.current_path(), literal + " is not a finite number (too large for a double)");
    }
}

} // namespace dlsm::config
