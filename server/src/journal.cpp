// A job's append-only events journal (journal.hpp).
#include "journal.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>

#include "dlsm/base/error.hpp"

namespace dlsm::server {

namespace fs = std::filesystem;

int Journal::fd() const {
    if (!fd_) {
        fd_.reset(
            ::open(file_.c_str(), O_RDWR | O_CREAT | O_APPEND | O_CLOEXEC | O_NOFOLLOW, 0600));
        if (!fd_)
            throw Error(ErrorCode::Io, file_.string() + ": cannot open: " + std::strerror(errno));
    }
    return fd_.get();
}

void Journal::release() {
    if (!dirty_)
        fd_.reset();
}

Journal::Journal(fs::path file) : file_(std::move(file)) {
    fd();
    // Index the complete lines; cut a torn tail.
    offsets_.push_back(0);
    std::int64_t pos = 0;
    char buf[65536];
    while (true) {
        const std::size_t n =
            pread_full(fd_.get(), buf, sizeof buf, pos, file_.string() + ": cannot read");
        if (n == 0)
            break;
        for (std::size_t i = 0; i < n; ++i) {
            if (buf[i] == '\n')
                offsets_.push_back(pos + std::int64_t(i) + 1);
        }
        pos += std::int64_t(n);
    }
    if (pos != offsets_.back()) {
        if (::ftruncate(fd_.get(), off_t(offsets_.back())) != 0) {
            throw Error(ErrorCode::Io, file_.string() + ": cannot cut the torn last line: " +
                                           std::strerror(errno));
        }
        ::fsync(fd_.get());
    }
    fd_.reset(); // opened again when used (journal.hpp, "Descriptors")
}

std::int64_t Journal::append(nlohmann::json event) {
    const std::int64_t seq = last() + 1;
    nlohmann::json line{{"seq", seq}, {"time", utc_now_millis()}};
    for (auto& [k, v] : event.items())
        line[k] = std::move(v);
    const std::string text =
        line.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace) + "\n";
    write_all(fd(), text.data(), text.size(), file_.string() + ": cannot append");
    offsets_.push_back(offsets_.back() + std::int64_t(text.size()));
    dirty_ = true;
    return seq;
}

void Journal::sync() {
    if (!dirty_)
        return;
    if (::fdatasync(fd_.get()) != 0) {
        throw Error(ErrorCode::Io, file_.string() + ": cannot fsync: " + std::strerror(errno));
    }
    dirty_ = false;
}

nlohmann::json Journal::read_line(std::int64_t seq) const {
    const std::int64_t begin = offsets_[std::size_t(seq - 1)];
    const std::int64_t end = offsets_[std::size_t(seq)];
    std::string text(std::size_t(end - begin), '\0');
    pread_full(fd(), text.data(), text.size(), begin, file_.string() + ": cannot read");
    auto j = nlohmann::json::parse(text, nullptr, false);
    if (j.is_discarded() || !j.is_object()) {
        return {{"seq", seq},
                {"type", "note"},
                {"message", "event " + std::to_string(seq) + " is unreadable"}};
    }
    j["seq"] = seq;
    return j;
}

std::vector<nlohmann::json> Journal::read(std::int64_t after, std::size_t max) const {
    std::vector<nlohmann::json> out;
    // Clamped before the +1: `after` may be anything a caller passes, INT64_MAX included.
    const std::int64_t first = std::clamp<std::int64_t>(after, 0, last()) + 1;
    for (std::int64_t s = first; s <= last() && out.size() < max; ++s) {
        out.push_back(read_line(s));
    }
    return out;
}

void Journal::for_each(const std::function<void(const nlohmann::json&)>& fn) const {
    for (std::int64_t s = 1; s <= last(); ++s)
        fn(read_line(s));
}

} // namespace dlsm::server
