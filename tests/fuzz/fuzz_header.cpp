// Fuzz target: protocol::HeaderReader (common/src/protocol.cpp), the strict reader of every
// request header the daemon accepts and every reply the client reads, and the readers built on
// it: job_spec_from_json, parse_submit (common/src/protocol_job.cpp) and the name checks
// (common/src/protocol_names.cpp).
//
// Input: a header as frame 2 carries it (JSON text). Each member is read with every accessor
// and several ranges, strictly and leniently (allow_unknown, as replies are read).
//
// Properties beyond "no crash": a refusal is a ProtocolError naming a field within the
// header's paths, its message bounded (kMaxErrorMessageBytes); an accepted value is within the
// range asked for.
#include <cstdint>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "dlsm/protocol/protocol.hpp"
#include "dlsm/protocol/protocol_job.hpp"
#include "dlsm/protocol/protocol_names.hpp"
#include "fuzz_support.hpp"

namespace {

using namespace dlsm::protocol;
using nlohmann::json;

void check_refusal(const ProtocolError& e) {
    const std::size_t n = std::string_view(e.what()).size();
    FUZZ_CHECK(n <= dlsm::fuzz::kMaxErrorMessageBytes,
               std::string(to_string(e.code())) + " message of " + std::to_string(n) + " bytes");
    FUZZ_CHECK(e.field().size() <= dlsm::fuzz::kMaxErrorMessageBytes,
               "field of " + std::to_string(e.field().size()) + " bytes");
    // The error reply must encode.
    try {
        (void)encode(Message(Type::Error, error_header(e, 1)));
    } catch (const ProtocolError& bad) {
        FUZZ_CHECK(false, std::string("the error reply does not encode: ") + bad.what());
    }
}

template <class F> void refused_or_ok(F&& f) {
    try {
        f();
    } catch (const ProtocolError& e) {
        check_refusal(e);
    }
}

// Every accessor on every member (the first 16), then finish().
void read_all(const json& header, bool allow_unknown) {
    refused_or_ok([&] {
        HeaderReader r(header, "header", allow_unknown);
        std::vector<std::string> keys;
        for (const auto& [key, value] : header.items()) {
            if (keys.size() == 16)
                break;
            keys.push_back(key);
        }
        for (const std::string& key : keys) {
            const char* k = key.c_str();
            refused_or_ok([&] {
                const auto x = r.integer(k, -5, 1 << 20);
                FUZZ_CHECK(x >= -5 && x <= (1 << 20), key);
            });
            refused_or_ok([&] { (void)r.integer(k, INT64_MIN, INT64_MAX); });
            refused_or_ok([&] { (void)r.opt_integer(k, 0, std::int64_t(1) << 53); });
            refused_or_ok([&] { (void)r.number(k); });
            refused_or_ok([&] { (void)r.boolean(k); });
            refused_or_ok([&] { (void)r.opt_boolean(k); });
            refused_or_ok([&] {
                const std::string s = r.string(k, 1, 64);
                FUZZ_CHECK(s.size() >= 1 && s.size() <= 64, key);
                refused_or_ok([&] { check_upload_name(s, r.path_of(k)); });
                refused_or_ok([&] { check_key(s, r.path_of(k)); });
                refused_or_ok([&] { check_job_id(s, r.path_of(k)); });
                refused_or_ok([&] { check_job_name(s, r.path_of(k)); });
            });
            refused_or_ok([&] {
                const std::string s = r.string(k, 0, kMaxHeaderBytes);
                refused_or_ok([&] { check_upload_name(s, r.path_of(k)); });
                refused_or_ok([&] { check_job_name(s, r.path_of(k)); });
            });
            refused_or_ok([&] { (void)r.opt_string(k, 0, 8); });
            refused_or_ok([&] {
                const json& a = r.array(k, 4);
                FUZZ_CHECK(a.size() <= 4, key);
            });
            refused_or_ok([&] {
                const json& o = r.object(k);
                refused_or_ok([&] { (void)job_spec_from_json(o, r.path_of(k), !allow_unknown); });
            });
            (void)r.any(k);
        }
        refused_or_ok([&] { (void)r.has("req"); });
        r.finish();
    });
}

} // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    // Parsed as decode() parses frame 2.
    const auto parsed = dlsm::fuzz::parse_header_json(data, size);
    if (!parsed)
        return 0;
    const json& header = *parsed;
    (void)request_id_of(header);
    read_all(header, false);
    read_all(header, true);
    refused_or_ok([&] { (void)job_spec_from_json(header, "header", true); });
    refused_or_ok([&] {
        const SubmitRequest q = parse_submit(header);
        FUZZ_CHECK(q.spec.cores() >= 1, "cores");
        (void)fingerprint(q);
    });
    return 0;
}
