#pragma once
// Credit-based chunked file transfer (docs/PROTOCOL.md, "File transfer"), the same in both
// directions: the sender announces a manifest (relative path, size, SHA-256, complete-or-not);
// the receiver asks for (file, offset, length) chunks with at most `window` requests in flight,
// writes "<name>.part", verifies the SHA-256 and renames. The sender keeps no per-transfer
// state: every chunk request names the file, its SHA-256, the offset and the length.
//
// This header holds the manifest entries and the receiver's window (pure bookkeeping, no I/O):
// the daemon uses it to pull uploads, the client to pull results.

#include <cstddef>
#include <cstdint>
#include <deque>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

namespace dlsm::protocol {

inline constexpr std::size_t kMaxManifestFiles = 1024;               // files of one upload
inline constexpr std::int64_t kMaxFileBytes = std::int64_t(1) << 50; // announced size range

// One file of a manifest. `sha256` is empty for a result file that is not complete yet (it
// still grows: run.json, history.csv and progress.jsonl while the job runs).
struct FileEntry {
    std::string path;      // relative, check_upload_name() rules
    std::int64_t size = 0; // bytes
    std::string sha256;    // 64 lower-case hex digits, or "" when !complete
    bool complete = true;  // final content: may be fetched and verified
};

bool is_sha256_hex(std::string_view text);

nlohmann::json to_json(const FileEntry& entry);
// Reads a manifest array (`path` names it in errors): every entry {path, size, sha256[,
// complete]} with the name rules of check_upload_name (InvalidName), size in [0,
// kMaxFileBytes], sha256 hex when complete (InvalidField); no path twice and no path that is a
// folder of another (InvalidName). `strict`: unknown keys refused (requests).
std::vector<FileEntry> parse_manifest(const nlohmann::json& array, const std::string& path,
                                      std::size_t max_files, bool strict);

// The receiver's side of one transfer: which chunks to ask for next. Chunks of one file are
// asked for in increasing offset and must arrive in that order (one ZeroMQ connection keeps
// order); data is accepted only at the file's contiguous end, so what a receiver holds is
// always a prefix of the file and a resumed transfer starts at its length.
class TransferWindow {
public:
    struct Request {
        std::size_t file = 0; // index returned by add()
        std::int64_t offset = 0;
        std::int64_t length = 0;
    };
    enum class Accept {
        Ok,         // append the data at `offset`: it extends the file's prefix
        Unexpected, // not asked for (late duplicate, wrong length): ignore the data
        Gap,        // asked for but an earlier chunk is missing: ignore; asked again later
    };

    TransferWindow(int window = kDefaultWindowRequests, std::int64_t chunk = kDefaultChunk);

    // A file of `size` bytes of which the receiver already holds the first `have` bytes.
    std::size_t add(std::string path, std::int64_t size, std::int64_t have = 0);
    // The next request to send while fewer than `window` are in flight; nullopt when the window
    // is full or everything has been asked for.
    std::optional<Request> next();
    Accept accept(std::size_t file, std::int64_t offset, std::int64_t length);
    // Forgets the requests in flight (the connection was lost or they timed out): they are
    // asked again from each file's prefix.
    void reset_in_flight();
    // Starts a file over from byte 0 (its content failed verification).
    void restart_file(std::size_t file);
    // Gives a file up (the sender refused it): its requests leave the window, none are made
    // again; all_done() no longer waits for it.
    void abandon(std::size_t file);
    bool abandoned(std::size_t file) const { return files_.at(file).abandoned; }

    const std::string& path(std::size_t file) const { return files_.at(file).path; }
    std::int64_t size(std::size_t file) const { return files_.at(file).size; }
    std::int64_t received(std::size_t file) const { return files_.at(file).received; }
    bool file_done(std::size_t file) const;
    bool all_done() const;
    std::size_t files() const { return files_.size(); }
    int in_flight() const { return int(in_flight_.size()); }
    std::int64_t bytes_received() const;
    std::int64_t bytes_total() const;

    static constexpr int kDefaultWindowRequests = 8;
    static constexpr std::int64_t kDefaultChunk = 1024 * 1024;

private:
    struct File {
        std::string path;
        std::int64_t size = 0;
        std::int64_t received = 0;  // contiguous prefix held
        std::int64_t requested = 0; // asked for up to here
        bool abandoned = false;
    };
    int window_;
    std::int64_t chunk_;
    std::vector<File> files_;
    std::deque<Request> in_flight_;
    std::size_t cursor_ = 0; // first file that may still need requests
};

} // namespace dlsm::protocol
