// Fuzz target: the manifest reader protocol::parse_manifest (common/src/protocol_transfer.cpp),
// which reads the file list of a submit request (strict) and of a file_list reply (lenient),
// then the receiver's TransferWindow fed with the accepted entries.
//
// Input: JSON text, an array of {path, size, sha256[, complete]} (or any JSON: refused).
//
// Properties beyond "no crash": an accepted manifest holds valid, distinct names, none the
// folder of another, sizes in [0, kMaxFileBytes], hashes of complete files hex; a transfer
// window over it asks only for bytes inside the files and finishes when every chunk arrives.
#include <algorithm>
#include <cstdint>
#include <set>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "dlsm/protocol/protocol.hpp"
#include "dlsm/protocol/protocol_names.hpp"
#include "dlsm/protocol/protocol_transfer.hpp"
#include "fuzz_support.hpp"

namespace {

using namespace dlsm::protocol;
using nlohmann::json;

void check_accepted(const std::vector<FileEntry>& files) {
    std::set<std::string> names;
    for (const FileEntry& f : files) {
        bool valid = true;
        try {
            check_upload_name(f.path, "accepted path");
        } catch (const ProtocolError&) {
            valid = false;
        }
        FUZZ_CHECK(valid, "an accepted path breaks the name rules: " + f.path);
        FUZZ_CHECK(f.size >= 0 && f.size <= kMaxFileBytes, f.path);
        FUZZ_CHECK(!f.complete || is_sha256_hex(f.sha256), f.path);
        FUZZ_CHECK(names.insert(f.path).second, "listed twice: " + f.path);
    }
    // Pairwise (an independent check of the reader's sorted scan), for the first 64 names.
    std::vector<std::string> some(names.begin(), names.end());
    some.resize(std::min<std::size_t>(some.size(), 64));
    for (const std::string& a : some) {
        for (const std::string& b : some) {
            FUZZ_CHECK(b.compare(0, a.size() + 1, a + "/") != 0, a + " is the folder of " + b);
        }
    }
    // A receiver pulling the files, chunks of 1 KiB, 3 in flight, every chunk delivered; the
    // sizes are capped so that the walk stays short.
    TransferWindow w(3, 1024);
    for (const FileEntry& f : files)
        w.add(f.path, std::min<std::int64_t>(f.size, 8 * 1024), f.size % 7);
    for (int steps = 0; steps < 100000 && !w.all_done(); ++steps) {
        const auto r = w.next();
        FUZZ_CHECK(r.has_value(), "the window stalls with nothing in flight");
        FUZZ_CHECK(r->offset >= 0 && r->length > 0 && r->offset + r->length <= w.size(r->file),
                   "request outside the file");
        FUZZ_CHECK(w.accept(r->file, r->offset, r->length) == TransferWindow::Accept::Ok, "accept");
    }
    FUZZ_CHECK(w.all_done() && w.bytes_received() == w.bytes_total(), "transfer not done");
}

} // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    // Parsed as decode() parses frame 2.
    const auto parsed = dlsm::fuzz::parse_header_json(data, size);
    if (!parsed)
        return 0;
    const json& manifest = *parsed;
    for (const bool strict : {true, false}) {
        try {
            check_accepted(parse_manifest(manifest, "header.files", kMaxManifestFiles, strict));
        } catch (const ProtocolError& e) {
            const std::size_t n = std::string_view(e.what()).size();
            FUZZ_CHECK(n <= dlsm::fuzz::kMaxErrorMessageBytes, std::string(to_string(e.code())) +
                                                                   " message of " +
                                                                   std::to_string(n) + " bytes");
            try {
                (void)encode(Message(Type::Error, error_header(e, 1)));
            } catch (const ProtocolError& bad) {
                FUZZ_CHECK(false, std::string("the error reply does not encode: ") + bad.what());
            }
        }
    }
    return 0;
}
