// Manifest entries and the receiver's window of the chunked transfer (protocol_transfer.hpp).
#include "dlsm/protocol/protocol_transfer.hpp"

#include <algorithm>
#include <set>

#include "dlsm/protocol/protocol.hpp"
#include "dlsm/protocol/protocol_names.hpp"

namespace dlsm::protocol {

bool is_sha256_hex(std::string_view text) {
    return text.size() == 64 && std::all_of(text.begin(), text.end(), [](char c) {
               return (c >= '0' && c <= '9') || (c >= 'a' && c <= 'f');
           });
}

nlohmann::json to_json(const FileEntry& e) {
    nlohmann::json j{{"path", e.path}, {"size", e.size}, {"complete", e.complete}};
    j["sha256"] = e.sha256;
    return j;
}

std::vector<FileEntry> parse_manifest(const nlohmann::json& array, const std::string& path,
                                      std::size_t max_files, bool strict) {
    if (!array.is_array()) {
        throw ProtocolError(Code::InvalidField, path + ": must be an array", path);
    }
    if (array.size() > max_files) {
        throw ProtocolError(Code::InvalidField,
                            path + ": at most " + std::to_string(max_files) + " files; got " +
                                std::to_string(array.size()),
                            path);
    }
    std::vector<FileEntry> files;
    std::set<std::string> names;
    for (std::size_t i = 0; i < array.size(); ++i) {
        const std::string at = path + "[" + std::to_string(i) + "]";
        HeaderReader r(array[i], at, !strict);
        FileEntry e;
        e.path = r.string("path", 0, kMaxHeaderBytes);
        check_upload_name(e.path, r.path_of("path"));
        e.size = r.integer("size", 0, kMaxFileBytes);
        e.complete = r.opt_boolean("complete").value_or(true);
        e.sha256 = r.string("sha256", 0, 64);
        if (e.complete && !is_sha256_hex(e.sha256)) {
            throw ProtocolError(Code::InvalidField,
                                r.path_of("sha256") + ": must be 64 lower-case hex digits",
                                r.path_of("sha256"));
        }
        r.finish();
        if (!names.insert(e.path).second) {
            throw ProtocolError(Code::InvalidName, at + ".path \"" + e.path + "\": listed twice",
                                at + ".path");
        }
        files.push_back(std::move(e));
    }
    // No name may be a folder of another ("a" and "a/b").
    for (const auto& name : names) {
        const auto it = names.lower_bound(name + "/");
        if (it != names.end() && it->compare(0, name.size() + 1, name + "/") == 0) {
            throw ProtocolError(
                Code::InvalidName,
                path + ": \"" + name + "\" is a file and the folder of \"" + *it + "\"", path);
        }
    }
    return files;
}

// ---------------------------------------------------------------------------------------------
// TransferWindow

TransferWindow::TransferWindow(int window, std::int64_t chunk)
    : window_(std::clamp(window, 1, kMaxWindow)),
      chunk_(std::clamp<std::int64_t>(chunk, 1, std::int64_t(kMaxChunkBytes))) {}

std::size_t TransferWindow::add(std::string path, std::int64_t size, std::int64_t have) {
    File f;
    f.path = std::move(path);
    f.size = std::max<std::int64_t>(size, 0);
    f.received = std::clamp<std::int64_t>(have, 0, f.size);
    f.requested = f.received;
    files_.push_back(std::move(f));
    cursor_ = std::min(cursor_, files_.size() - 1);
    return files_.size() - 1;
}

std::optional<TransferWindow::Request> TransferWindow::next() {
    if (int(in_flight_.size()) >= window_)
        return std::nullopt;
    while (cursor_ < files_.size() &&
           (files_[cursor_].abandoned || files_[cursor_].requested >= files_[cursor_].size)) {
        ++cursor_;
    }
    if (cursor_ >= files_.size())
        return std::nullopt;
    File& f = files_[cursor_];
    Request r{cursor_, f.requested, std::min(chunk_, f.size - f.requested)};
    f.requested += r.length;
    in_flight_.push_back(r);
    return r;
}

TransferWindow::Accept TransferWindow::accept(std::size_t file, std::int64_t offset,
                                              std::int64_t length) {
    const auto it = std::find_if(in_flight_.begin(), in_flight_.end(), [&](const Request& r) {
        return r.file == file && r.offset == offset;
    });
    if (it == in_flight_.end() || it->length != length)
        return Accept::Unexpected;
    in_flight_.erase(it);
    File& f = files_.at(file);
    if (offset == f.received) {
        f.received += length;
        return Accept::Ok;
    }
    // An earlier chunk of this file is missing: drop the file's other requests and ask again
    // from its prefix.
    in_flight_.erase(std::remove_if(in_flight_.begin(), in_flight_.end(),
                                    [&](const Request& r) { return r.file == file; }),
                     in_flight_.end());
    f.requested = f.received;
    cursor_ = std::min(cursor_, file);
    return Accept::Gap;
}

void TransferWindow::reset_in_flight() {
    in_flight_.clear();
    for (auto& f : files_)
        f.requested = f.abandoned ? f.requested : f.received;
    cursor_ = 0;
}

void TransferWindow::restart_file(std::size_t file) {
    in_flight_.erase(std::remove_if(in_flight_.begin(), in_flight_.end(),
                                    [&](const Request& r) { return r.file == file; }),
                     in_flight_.end());
    File& f = files_.at(file);
    f.received = f.requested = 0;
    cursor_ = std::min(cursor_, file);
}

void TransferWindow::abandon(std::size_t file) {
    in_flight_.erase(std::remove_if(in_flight_.begin(), in_flight_.end(),
                                    [&](const Request& r) { return r.file == file; }),
                     in_flight_.end());
    files_.at(file).abandoned = true;
}

bool TransferWindow::file_done(std::size_t file) const {
    const File& f = files_.at(file);
    return f.received >= f.size;
}

bool TransferWindow::all_done() const {
    return std::all_of(files_.begin(), files_.end(),
                       [](const File& f) { return f.abandoned || f.received >= f.size; });
}

std::int64_t TransferWindow::bytes_received() const {
    std::int64_t n = 0;
    for (const auto& f : files_)
        n += f.received;
    return n;
}

std::int64_t TransferWindow::bytes_total() const {
    std::int64_t n = 0;
    for (const auto& f : files_)
        n += f.size;
    return n;
}

} // namespace dlsm::protocol
