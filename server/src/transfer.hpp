#pragma once
// The daemon's side of the chunked transfer (docs/PROTOCOL.md, "File transfer"):
// - ResultTable: the result files of a job the daemon advertises, with their SHA-256 computed
//   once per file version (size, mtime, inode) and remembered in the journal's result events;
// - read_result_chunk: serving one (file, offset, length) request, statelessly;
// - Upload: receiving a submitted model (the daemon is the receiver: it asks the client for
//   chunks through a TransferWindow, writes "<name>.part", verifies, renames).
// Paths from the network are opened beneath the job's folders only (open_beneath).

#include <cstdint>
#include <filesystem>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "dlsm/base/hash.hpp"
#include "dlsm/protocol/protocol_transfer.hpp"
#include "posix_util.hpp"

namespace dlsm::server {

// A result file as last seen: `complete` files have a final SHA-256 and may be fetched.
struct ResultFile {
    std::string path; // relative to the results folder
    std::int64_t size = 0;
    std::string sha256; // "" when !complete
    std::int64_t mtime_ns = 0;
    std::uint64_t ino = 0;
    bool complete = false;
};
nlohmann::json to_event(const ResultFile& file); // the body of a "result" event

// Which files of a results folder are results: frames/<name>.h5 under its final name (the
// solver renames a frame file into place when it is closed: such a file is complete at once),
// and the growing files run.json, history.csv, progress.jsonl (complete only once the attempt
// is over). checkpoint/ and *.tmp are never advertised.
bool is_frame_result(const std::string& relative);
bool is_growing_result(const std::string& relative);

class ResultTable {
public:
    // Rebuilds an entry from a journal "result" event (at load).
    void remember(const nlohmann::json& event);
    // Looks at every result file of `results_dir`; hashes the complete ones that are new or
    // changed. `attempt_over`: the growing files are final too. Returns the entries that are
    // new or changed (to be journaled). Throws Error(Io) only for the folder itself.
    std::vector<ResultFile> scan(const std::filesystem::path& results_dir, bool attempt_over);
    // The manifest: complete files with their hash, growing files with their current size.
    std::vector<protocol::FileEntry> manifest(const std::filesystem::path& results_dir) const;
    const ResultFile* find(const std::string& path) const;
    std::int64_t complete_bytes() const;
    std::size_t complete_files() const;
    // Forget everything (the results folder was cleared for a fresh attempt).
    void clear() { files_.clear(); }

private:
    std::map<std::string, ResultFile> files_;
};

// Reads `length` bytes at `offset` of `relative` beneath the results folder `results_fd` into
// `out` (which must hold `length` bytes). Throws ProtocolError(NoSuchFile) when the file cannot
// be opened beneath it or is shorter than offset + length.
void read_result_chunk(int results_fd, const std::string& relative, std::int64_t offset,
                       std::int64_t length, char* out);

// One model upload into a job's input/ folder. Resumable: constructed from what is on disk
// (complete files, "<name>.part" prefixes), it asks only for the missing bytes.
class Upload {
public:
    Upload(const std::filesystem::path& input_dir, const std::vector<protocol::FileEntry>& files,
           int window = protocol::TransferWindow::kDefaultWindowRequests,
           std::int64_t chunk = protocol::TransferWindow::kDefaultChunk);

    // Headers of the upload_get requests to send now ({path, offset, length, sha256}).
    std::vector<nlohmann::json> next_requests();
    enum class Result { Ignored, Accepted, Mismatch };
    // A chunk from the client. Mismatch: the file is complete but its SHA-256 is not the
    // announced one (mismatch_path names it; its .part is deleted). Throws Error(Io).
    Result accept(const std::string& path, std::int64_t offset, const std::string& data);
    // The connection changed or stalled: ask again for everything in flight.
    void reset_in_flight() { window_.reset_in_flight(); }
    bool done() const { return window_.all_done(); }
    int in_flight() const { return window_.in_flight(); }
    std::int64_t received() const { return window_.bytes_received(); }
    std::int64_t total() const { return window_.bytes_total(); }
    const std::string& mismatch_path() const { return mismatch_; }

    std::string peer; // routing id of the client that sends the bytes
    std::int64_t last_activity_ms = 0;
    std::int64_t last_request_ms = 0;

private:
    struct File {
        protocol::FileEntry entry;
        std::unique_ptr<Sha256> hash; // of the prefix received
        UniqueFd fd;                  // the open .part
    };
    // Checks the SHA-256 of a file whose bytes are all here: finishes it (true) or deletes its
    // .part and starts it over (false, mismatch_ set).
    bool verify_and_finish(std::size_t index);
    void finish_file(std::size_t index);
    UniqueFd input_fd_;
    std::vector<File> files_;
    std::map<std::string, std::size_t> index_;
    protocol::TransferWindow window_;
    std::string mismatch_;
};

} // namespace dlsm::server
