#pragma once
// A job's events journal (events.jsonl): append-only, one JSON object per line, numbered from 1
// by position (`seq` is also stored in each line). Appends are written at once and fsynced by
// sync(), which the server loop calls once per iteration for every journal it appended to: an
// event a client has seen is on disk (replies go out after the sync).
//
// Crash safety: a torn last line (no newline, from a crash during write) is cut off when the
// journal is opened; every complete line keeps its number. A line that is not JSON is served
// as a "note" event saying so (the numbering never shifts).
//
// Descriptors: the file is open only while it is used. append(), read() and for_each() open it
// when it is closed; release() closes it unless an append awaits its sync (the server loop
// calls it after the syncs of each iteration), so an idle job holds no descriptor. The index of
// line offsets stays in memory (8 bytes per event).

#include <cstdint>
#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "posix_util.hpp"

namespace dlsm::server {

class Journal {
public:
    // Opens or creates `file` (0600). Throws Error(Io).
    explicit Journal(std::filesystem::path file);

    std::int64_t last() const { return std::int64_t(offsets_.size()) - 1; }
    // Appends {"seq": last()+1, "time": now, …event}; returns the number. Throws Error(Io).
    std::int64_t append(nlohmann::json event);
    // fdatasync (on the descriptor the appends were written with) when something was appended
    // since the last sync. Throws Error(Io).
    void sync();
    bool dirty() const { return dirty_; }
    // Closes the file unless an append awaits its sync; the next use opens it again.
    void release();
    bool is_open() const { return bool(fd_); }
    // Events after `after`, at most `max`, in order; none when `after` >= last(). Any `after`
    // is safe (negative reads from the first event).
    std::vector<nlohmann::json> read(std::int64_t after, std::size_t max) const;
    // Calls fn on every event in order (used once at load to rebuild in-memory state).
    void for_each(const std::function<void(const nlohmann::json&)>& fn) const;

private:
    nlohmann::json read_line(std::int64_t seq) const;
    // The open file (opened O_APPEND when closed). Throws Error(Io).
    int fd() const;
    std::filesystem::path file_;
    mutable UniqueFd fd_;
    std::vector<std::int64_t> offsets_; // offsets_[k-1] = start of line k; back() = end of file
    bool dirty_ = false;
};

} // namespace dlsm::server
