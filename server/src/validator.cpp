// The model validator helper of the daemon (validator.hpp).
#include "validator.hpp"

#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>

#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include "dlsm/base/error.hpp"
#include "dlsm/base/process.hpp"

namespace dlsm::server {

namespace fs = std::filesystem;

Validator::Validator(std::vector<std::string> command, Deadline deadline)
    : command_(std::move(command)), deadline_(deadline) {}

std::int64_t ValidationDeadline::for_bytes(std::uintmax_t bytes) const {
    const std::uintmax_t mib = (bytes + (1u << 20) - 1) >> 20;
    const std::uintmax_t room = std::uintmax_t(std::max<std::int64_t>(max_ms - base_ms, 0));
    const std::uintmax_t extra = ms_per_mib > 0 ? std::min(mib, room / std::uintmax_t(ms_per_mib)) *
                                                      std::uintmax_t(ms_per_mib)
                                                : 0;
    return std::min<std::int64_t>(base_ms + std::int64_t(extra), max_ms);
}

Validator::~Validator() {
    stop_helper();
}

void Validator::start_helper() {
    SpawnOptions o;
    o.argv = command_;
    o.search_path = false;
    o.in = Stdio::pipe();
    o.out = Stdio::pipe();
    o.signals = SignalReset::All;
    reaped_status_ = -1;
    Child child;
    try {
        child = spawn(o);
    } catch (const SpawnError& e) {
        pid_ = -1;
        throw Error(ErrorCode::Io, "cannot start the model validator " + command_[0] + ": " +
                                       std::strerror(e.error_number()));
    }
    pid_ = child.pid;
    in_ = std::move(child.in);
    out_ = std::move(child.out);
    ::fcntl(out_.get(), F_SETFL, O_NONBLOCK);
    buffer_.clear();
}

void Validator::reaped(pid_t pid, int status) {
    if (pid != pid_ || pid <= 0)
        return;
    pid_ = -1;
    reaped_status_ = status;
}

void Validator::stop_helper() {
    in_.reset();
    out_.reset();
    if (pid_ > 0) {
        ::kill(pid_, SIGKILL);
        ::waitpid(pid_, nullptr, 0);
    }
    pid_ = -1;
    busy_ = false;
}

void Validator::send_next() {
    if (busy_ || queue_.empty())
        return;
    if (!in_)
        start_helper();
    const std::string line = queue_.front().dir.string() + "\n";
    if (line.find('\n') != line.size() - 1)
        throw Error(ErrorCode::Internal, "validator: bad folder name");
    if (::write(in_.get(), line.data(), line.size()) != ssize_t(line.size())) {
        // The helper is gone: start it again once.
        stop_helper();
        start_helper();
        if (::write(in_.get(), line.data(), line.size()) != ssize_t(line.size())) {
            throw Error(ErrorCode::Io, "cannot talk to the model validator");
        }
    }
    busy_ = true;
    timeout_ms_ = deadline_.for_bytes(queue_.front().bytes);
    started_ms_ = unix_ms();
}

void Validator::submit(const std::string& job, const fs::path& dir, std::uintmax_t bytes) {
    if (pending(job))
        return;
    forgotten_.erase(std::remove(forgotten_.begin(), forgotten_.end(), job), forgotten_.end());
    queue_.push_back({job, dir, bytes});
    send_next();
}

void Validator::forget(const std::string& job) {
    if (!busy_ || queue_.empty() || queue_.front().job != job) {
        queue_.erase(std::remove_if(queue_.begin(), queue_.end(),
                                    [&](const Item& i) { return i.job == job; }),
                     queue_.end());
        return;
    }
    forgotten_.push_back(job); // its answer is on the way: dropped when it comes
}

bool Validator::pending(const std::string& job) const {
    return std::any_of(queue_.begin(), queue_.end(), [&](const Item& i) { return i.job == job; });
}

std::vector<Validator::Result> Validator::poll() {
    std::vector<Result> done;
    auto finish = [&](bool valid, std::string message) {
        const Item item = queue_.front();
        queue_.pop_front();
        busy_ = false;
        const auto f = std::find(forgotten_.begin(), forgotten_.end(), item.job);
        if (f != forgotten_.end()) {
            forgotten_.erase(f);
        } else {
            done.push_back({item.job, valid, std::move(message)});
        }
    };
    bool dead = false;
    if (out_) {
        char buf[65536];
        while (true) {
            const ssize_t n = ::read(out_.get(), buf, sizeof buf);
            if (n > 0) {
                buffer_.append(buf, std::size_t(n));
                continue;
            }
            if (n == 0)
                dead = true;
            break; // EAGAIN: all read
        }
    }
    for (std::size_t nl; busy_ && (nl = buffer_.find('\n')) != std::string::npos;) {
        const auto j = nlohmann::json::parse(buffer_.substr(0, nl), nullptr, false);
        buffer_.erase(0, nl + 1);
        if (!j.is_object())
            continue;
        finish(j.value("valid", false),
               j.value("message", std::string("the validator's answer is unreadable")));
    }
    const bool timed_out = busy_ && unix_ms() - started_ms_ > timeout_ms_;
    if (dead || timed_out) {
        int st = reaped_status_;
        bool reaped = pid_ <= 0 && st >= 0;
        if (pid_ > 0) {
            ::kill(pid_, SIGKILL);
            reaped = ::waitpid(pid_, &st, 0) == pid_;
        }
        reaped_status_ = -1;
        std::string why =
            timed_out ? "the model validator took more than " + std::to_string(timeout_ms_ / 1000) +
                            " s (the limit for a model of this size; a damaged HDF5 file can make "
                            "libhdf5 loop)"
                      : "the model validator crashed on this model";
        if (!timed_out && reaped && WIFSIGNALED(st))
            why += " (" + std::string(strsignal(WTERMSIG(st))) + ")";
        pid_ = -1;
        in_.reset();
        out_.reset();
        if (busy_) {
            spdlog::warn("job {}: {}", queue_.front().job, why);
            finish(false, why);
        }
        busy_ = false;
    }
    send_next();
    return done;
}

} // namespace dlsm::server
