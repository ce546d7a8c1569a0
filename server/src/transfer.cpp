// The daemon's side of the chunked transfer (transfer.hpp).
#include "transfer.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <system_error>

#include "dlsm/base/error.hpp"
#include "dlsm/protocol/protocol.hpp"

namespace dlsm::server {

namespace fs = std::filesystem;
using nlohmann::json;
using protocol::Code;
using protocol::ProtocolError;

namespace {

bool ends_with(const std::string& s, const std::string& suffix) {
    return s.size() >= suffix.size() &&
           s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

struct Stat {
    std::int64_t size = 0, mtime_ns = 0;
    std::uint64_t ino = 0;
};

// A regular file (never a link) beneath the results folder.
std::optional<Stat> stat_regular(const fs::path& path) {
    struct stat st {};
    if (::lstat(path.c_str(), &st) != 0 || !S_ISREG(st.st_mode))
        return std::nullopt;
    return Stat{std::int64_t(st.st_size),
                std::int64_t(st.st_mtim.tv_sec) * 1000000000 + st.st_mtim.tv_nsec,
                std::uint64_t(st.st_ino)};
}

} // namespace

json to_event(const ResultFile& f) {
    return {{"type", "result"},   {"path", f.path},         {"size", f.size},
            {"sha256", f.sha256}, {"complete", f.complete}, {"mtime_ns", f.mtime_ns},
            {"ino", f.ino}};
}

bool is_frame_result(const std::string& rel) {
    if (rel.rfind("frames/", 0) != 0)
        return false;
    const std::string name = rel.substr(7);
    return !name.empty() && name.find('/') == std::string::npos && name.front() != '.' &&
           ends_with(name, ".h5");
}

bool is_growing_result(const std::string& rel) {
    return rel == "run.json" || rel == "history.csv" || rel == "progress.jsonl";
}

// ---------------------------------------------------------------------------------------------
// ResultTable

void ResultTable::remember(const json& e) {
    ResultFile f;
    f.path = e.value("path", std::string());
    if (!is_frame_result(f.path) && !is_growing_result(f.path))
        return;
    f.size = e.value("size", std::int64_t(0));
    f.sha256 = e.value("sha256", std::string());
    f.complete = e.value("complete", false) && protocol::is_sha256_hex(f.sha256);
    f.mtime_ns = e.value("mtime_ns", std::int64_t(0));
    f.ino = e.value("ino", std::uint64_t(0));
    files_[f.path] = f;
}

std::vector<ResultFile> ResultTable::scan(const fs::path& dir, bool attempt_over) {
    std::vector<std::string> names;
    std::error_code ec;
    for (const auto& e : fs::directory_iterator(dir / "frames", ec)) {
        const std::string rel = "frames/" + e.path().filename().string();
        if (is_frame_result(rel))
            names.push_back(rel);
    }
    for (const char* g : {"run.json", "history.csv", "progress.jsonl"})
        names.emplace_back(g);

    std::vector<ResultFile> changed;
    for (const auto& rel : names) {
        const auto st = stat_regular(dir / rel);
        if (!st) {
            files_.erase(rel);
            continue;
        }
        const bool final_now = is_frame_result(rel) || attempt_over;
        auto it = files_.find(rel);
        const bool same = it != files_.end() && it->second.size == st->size &&
                          it->second.mtime_ns == st->mtime_ns && it->second.ino == st->ino;
        if (same && (it->second.complete || !final_now)) {
            continue;
        }
        ResultFile f;
        f.path = rel;
        f.size = st->size;
        f.mtime_ns = st->mtime_ns;
        f.ino = st->ino;
        f.complete = final_now;
        if (final_now) {
            try {
                f.sha256 = sha256_file(dir / rel);
            } catch (const Error&) {
                continue; // vanished meanwhile: seen on the next scan
            }
            // The file may have changed while it was hashed: keep the entry only if not.
            const auto again = stat_regular(dir / rel);
            if (!again || again->size != f.size || again->mtime_ns != f.mtime_ns ||
                again->ino != f.ino)
                continue;
        }
        if (!final_now && it != files_.end() && !it->second.complete) {
            // A growing file that grew: not worth an event each time.
            it->second = f;
            continue;
        }
        files_[rel] = f;
        changed.push_back(f);
    }
    return changed;
}

std::vector<protocol::FileEntry> ResultTable::manifest(const fs::path& dir) const {
    std::vector<protocol::FileEntry> out;
    for (const auto& [path, f] : files_) {
        protocol::FileEntry e;
        e.path = path;
        e.complete = f.complete;
        e.sha256 = f.complete ? f.sha256 : "";
        e.size = f.size;
        if (!f.complete) {
            if (const auto st = stat_regular(dir / path))
                e.size = st->size;
        }
        out.push_back(std::move(e));
    }
    return out;
}

const ResultFile* ResultTable::find(const std::string& path) const {
    const auto it = files_.find(path);
    return it == files_.end() ? nullptr : &it->second;
}

std::int64_t ResultTable::complete_bytes() const {
    std::int64_t n = 0;
    for (const auto& [p, f] : files_)
        n += f.complete ? f.size : 0;
    return n;
}

std::size_t ResultTable::complete_files() const {
    std::size_t n = 0;
    for (const auto& [p, f] : files_)
        n += f.complete;
    return n;
}

void read_result_chunk(int results_fd, const std::string& rel, std::int64_t offset,
                       std::int64_t length, char* out) {
    UniqueFd fd(open_beneath(results_fd, rel, O_RDONLY));
    if (!fd) {
        throw ProtocolError(Code::NoSuchFile, rel + ": cannot be opened: " + std::strerror(errno),
                            "path");
    }
    const std::size_t got = pread_full(fd.get(), out, std::size_t(length), offset, rel);
    if (std::int64_t(got) != length) {
        throw ProtocolError(Code::FileChanged,
                            rel + ": the file is shorter than the manifest says");
    }
}

// ---------------------------------------------------------------------------------------------
// Upload

Upload::Upload(const fs::path& input_dir, const std::vector<protocol::FileEntry>& files, int window,
               std::int64_t chunk)
    : input_fd_(open_dir(input_dir)), window_(window, chunk) {
    for (const auto& e : files) {
        File f;
        f.entry = e;
        f.hash = std::make_unique<Sha256>();
        std::int64_t have = 0;
        const auto final_st = stat_regular(input_dir / e.path);
        if (final_st && final_st->size == e.size) {
            have = e.size; // verified before it was renamed
        } else if (const auto part = stat_regular(input_dir / (e.path + ".part"))) {
            have = std::min(part->size, e.size);
            // Re-hash the prefix held (a resumed upload).
            f.fd.reset(open_beneath(input_fd_.get(), e.path + ".part", O_RDWR));
            if (!f.fd)
                throw Error(ErrorCode::Io,
                            e.path + ".part: cannot reopen: " + std::strerror(errno));
            std::string buf(1 << 20, '\0');
            for (std::int64_t at = 0; at < have;) {
                const std::size_t n = pread_full(
                    f.fd.get(), buf.data(),
                    std::size_t(std::min<std::int64_t>(have - at, std::int64_t(buf.size()))), at,
                    e.path + ".part");
                if (n == 0) {
                    have = at;
                    break;
                }
                f.hash->update(buf.data(), n);
                at += std::int64_t(n);
            }
            if (::ftruncate(f.fd.get(), off_t(have)) != 0) {
                throw Error(ErrorCode::Io,
                            e.path + ".part: cannot truncate: " + std::strerror(errno));
            }
        }
        index_[e.path] = files_.size();
        window_.add(e.path, e.size, have);
        files_.push_back(std::move(f));
    }
    // Files whose bytes are all here (empty ones, or a .part complete before a crash) are
    // verified and finished now.
    for (std::size_t i = 0; i < files_.size(); ++i) {
        if (window_.file_done(i) && !fs::exists(input_dir / files_[i].entry.path))
            verify_and_finish(i);
    }
}

std::vector<json> Upload::next_requests() {
    std::vector<json> out;
    while (auto r = window_.next()) {
        const auto& e = files_[r->file].entry;
        out.push_back(
            {{"path", e.path}, {"offset", r->offset}, {"length", r->length}, {"sha256", e.sha256}});
    }
    return out;
}

Upload::Result Upload::accept(const std::string& path, std::int64_t offset,
                              const std::string& data) {
    const auto it = index_.find(path);
    if (it == index_.end())
        return Result::Ignored;
    const std::size_t i = it->second;
    const auto verdict = window_.accept(i, offset, std::int64_t(data.size()));
    if (verdict != protocol::TransferWindow::Accept::Ok)
        return Result::Ignored;
    File& f = files_[i];
    if (!f.fd) {
        const std::string& name = f.entry.path;
        const auto slash = name.rfind('/');
        if (slash != std::string::npos)
            make_dirs_beneath(input_fd_.get(), name.substr(0, slash));
        f.fd.reset(open_beneath(input_fd_.get(), name + ".part", O_RDWR | O_CREAT));
        if (!f.fd)
            throw Error(ErrorCode::Io, name + ".part: cannot create: " + std::strerror(errno));
    }
    pwrite_all(f.fd.get(), data.data(), data.size(), offset, f.entry.path + ".part: cannot write");
    f.hash->update(data.data(), data.size());
    if (window_.file_done(i) && !verify_and_finish(i))
        return Result::Mismatch;
    return Result::Accepted;
}

bool Upload::verify_and_finish(std::size_t i) {
    File& f = files_[i];
    if (f.hash->hex() == f.entry.sha256) {
        finish_file(i);
        return true;
    }
    f.fd.reset();
    const std::string& name = f.entry.path;
    const auto slash = name.rfind('/');
    UniqueFd parent = slash == std::string::npos
                          ? UniqueFd(::dup(input_fd_.get()))
                          : make_dirs_beneath(input_fd_.get(), name.substr(0, slash));
    const std::string base = slash == std::string::npos ? name : name.substr(slash + 1);
    ::unlinkat(parent.get(), (base + ".part").c_str(), 0);
    window_.restart_file(i);
    f.hash = std::make_unique<Sha256>();
    mismatch_ = name;
    return false;
}

// The file's bytes are verified: fsync, then rename "<name>.part" → "<name>" inside its folder (no
// path resolution beyond the folder's descriptor), then fsync the folder.
void Upload::finish_file(std::size_t i) {
    File& f = files_[i];
    const std::string& name = f.entry.path;
    const auto slash = name.rfind('/');
    UniqueFd parent = slash == std::string::npos
                          ? UniqueFd(::dup(input_fd_.get()))
                          : make_dirs_beneath(input_fd_.get(), name.substr(0, slash));
    const std::string base = slash == std::string::npos ? name : name.substr(slash + 1);
    if (!f.fd) {
        // Empty file (never written): create its .part now.
        f.fd.reset(::openat(parent.get(), (base + ".part").c_str(),
                            O_RDWR | O_CREAT | O_NOFOLLOW | O_CLOEXEC, 0600));
        if (!f.fd)
            throw Error(ErrorCode::Io, name + ".part: cannot create: " + std::strerror(errno));
    }
    if (::fsync(f.fd.get()) != 0)
        throw Error(ErrorCode::Io, name + ".part: cannot fsync: " + std::strerror(errno));
    f.fd.reset();
    if (::renameat(parent.get(), (base + ".part").c_str(), parent.get(), base.c_str()) != 0) {
        throw Error(ErrorCode::Io,
                    name + ": cannot rename the .part into place: " + std::strerror(errno));
    }
    ::fsync(parent.get());
}

} // namespace dlsm::server
