// `dlsm fetch JOB [-o DIR] [--follow]`: downloads a job's result files with the credit-based
// chunked transfer (docs/PROTOCOL.md, "File transfer"): manifest first; `window` chunk requests
// in flight; each file written to "<name>.part", its SHA-256 computed as the bytes arrive (on a
// hashing thread fed the received chunks, so that hashing overlaps with receiving), compared
// with the manifest's, then renamed. A killed fetch resumes: DIR/.dlsm-fetch.json records which
// hash each .part belongs to (written before any byte of the .part), so a later fetch continues
// the .part if the file is still the same and starts it over otherwise; the verified files it
// records (written at most once a second, and at the end of each round) are skipped, and a
// verified file it does not record yet is hashed again and skipped when it matches. --follow
// keeps fetching as the solver closes files, until the job ends, then merges (merge_results).
#include <fcntl.h>
#include <malloc.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <condition_variable>
#include <cstring>
#include <deque>
#include <fstream>
#include <iostream>
#include <map>
#include <memory>
#include <mutex>
#include <thread>
#include <utility>
#include <vector>

#include <CLI/CLI.hpp>
#include <fmt/format.h>

#include "cli_support.hpp"
#include "commands.hpp"
#include "dlsm/base/hash.hpp"
#include "dlsm/collector/collector.hpp"
#include "dlsm/protocol/protocol_job.hpp"
#include "dlsm/protocol/protocol_names.hpp"
#include "dlsm/protocol/protocol_transfer.hpp"
#include "dlsm/results/result_files.hpp"
#include "job_connection.hpp"
#include "job_util.hpp"

namespace dlsm::client {

namespace fs = std::filesystem;
using nlohmann::json;
using protocol::FileEntry;
using protocol::Type;

namespace {

constexpr const char* kFetchState = ".dlsm-fetch.json";

struct FetchArgs {
    std::string job;
    fs::path out;
    bool follow = false;
    bool no_merge = false;
    bool json = false;
    bool force = false;
    int window = protocol::kDefaultWindow;
    std::int64_t chunk = std::int64_t(protocol::kDefaultChunkBytes);
    double limit_rate = 0; // bytes/s, 0: none
    ServerOptions server;
};

// The manifest of the job as the daemon has it now (all pages).
struct Manifest {
    std::vector<FileEntry> files;
    std::string state;
    bool final = false;
    std::int64_t events = 0;
};

Manifest get_manifest(Connection& conn, const std::string& job) {
    Manifest m;
    std::string after;
    while (true) {
        const auto r = conn.call(Type::Manifest, {{"job", job}, {"after", after}});
        auto page = protocol::parse_manifest(r.header.value("files", json::array()),
                                             "file_list.files", 1 << 20, false);
        m.state = r.header.value("state", std::string());
        m.final = r.header.value("final", false);
        m.events = r.header.value("events", std::int64_t(0));
        for (auto& f : page)
            m.files.push_back(std::move(f));
        if (!r.header.value("more", false) || page.empty())
            break;
        after = m.files.back().path;
    }
    return m;
}

// SHA-256 of the files being fetched, computed on threads of their own ("lanes") from the
// received chunks (ZeroMQ frames, kept alive until hashed: no copy), so that hashing overlaps
// with receiving and writing. A file always goes to lane `file % lanes`, which hashes its chunks
// in the order add() was called for them. Contract: finish(file, hash) after the file's last
// add(); its hex digest is then returned by take_done()/drain() (files of one lane in the order
// finished). Every Sha256 given must outlive the Hasher (its destructor joins the threads and
// drops what was not hashed yet). add() blocks while a lane holds `max_queued` bytes or more,
// so memory stays bounded when hashing is slower than the network.
class Hasher {
public:
    Hasher(int lanes, std::size_t max_queued) : max_queued_(max_queued) {
        for (int i = 0; i < std::max(lanes, 1); ++i)
            lanes_.push_back(std::make_unique<Lane>());
        for (auto& lane : lanes_)
            lane->thread = std::thread([this, l = lane.get()] { run(*l); });
    }
    ~Hasher() {
        for (auto& lane : lanes_) {
            {
                std::lock_guard lock(lane->mutex);
                lane->stop = true;
            }
            lane->wake.notify_all();
        }
        for (auto& lane : lanes_)
            lane->thread.join();
    }
    Hasher(const Hasher&) = delete;
    Hasher& operator=(const Hasher&) = delete;

    void add(std::size_t file, Sha256* hash, zmq::message_t chunk) {
        Lane& lane = lane_of(file);
        std::unique_lock lock(lane.mutex);
        lane.space.wait(lock, [&] { return lane.queued_bytes < max_queued_; });
        lane.queued_bytes += chunk.size();
        lane.work.push_back({hash, std::move(chunk), file, false});
        lock.unlock();
        lane.wake.notify_one();
    }
    void finish(std::size_t file, Sha256* hash) {
        {
            std::lock_guard lock(done_mutex_);
            ++pending_files_; // before the lane can count it done
        }
        Lane& lane = lane_of(file);
        {
            std::lock_guard lock(lane.mutex);
            lane.work.push_back({hash, zmq::message_t(), file, true});
        }
        lane.wake.notify_one();
    }
    // The files whose hash is done (index given to finish(), hex digest), without waiting.
    std::vector<std::pair<std::size_t, std::string>> take_done() {
        std::lock_guard lock(done_mutex_);
        return std::exchange(done_, {});
    }
    // Waits until every file given to finish() is hashed and returns the ones not taken yet.
    std::vector<std::pair<std::size_t, std::string>> drain() {
        std::unique_lock lock(done_mutex_);
        all_done_.wait(lock, [&] { return pending_files_ == 0; });
        return std::exchange(done_, {});
    }

private:
    struct Item {
        Sha256* hash;
        zmq::message_t chunk;
        std::size_t file;
        bool end;
    };
    struct Lane {
        std::mutex mutex;
        std::condition_variable wake;  // work queued, or stop
        std::condition_variable space; // bytes hashed
        std::deque<Item> work;
        std::size_t queued_bytes = 0;
        bool stop = false;
        std::thread thread;
    };
    Lane& lane_of(std::size_t file) { return *lanes_[file % lanes_.size()]; }
    void run(Lane& lane) {
        std::unique_lock lock(lane.mutex);
        while (true) {
            lane.wake.wait(lock, [&] { return lane.stop || !lane.work.empty(); });
            if (lane.stop)
                return;
            Item item = std::move(lane.work.front());
            lane.work.pop_front();
            lock.unlock();
            std::string hex;
            if (item.end) {
                hex = item.hash->hex();
                std::lock_guard done_lock(done_mutex_);
                done_.emplace_back(item.file, std::move(hex));
                if (--pending_files_ == 0)
                    all_done_.notify_all();
            } else {
                item.hash->update(item.chunk.data(), item.chunk.size());
            }
            const std::size_t size = item.chunk.size();
            item.chunk = zmq::message_t(); // freed outside the lock
            lock.lock();
            lane.queued_bytes -= size;
            lane.space.notify_all();
        }
    }

    const std::size_t max_queued_;
    std::vector<std::unique_ptr<Lane>> lanes_;
    std::mutex done_mutex_;
    std::condition_variable all_done_; // pending_files_ reached 0
    std::vector<std::pair<std::size_t, std::string>> done_;
    std::size_t pending_files_ = 0;
};

// Chunks queued per hashing lane at most: enough to keep receiving while a chunk is hashed, few
// enough that the buffers stay in the CPU's caches (2-core bench machine: 1, 2 or 4 alike, 16 costs
// more CPU).
constexpr std::size_t kHashQueueChunks = 2;

// Hashing lanes: one, or two where the CPU has cores to spare (SHA-256 at ~1.6 GB/s per core
// is then the slowest step; two files are hashed at once). On a 2-core machine the daemon, the
// ZeroMQ I/O thread and the writes already share the cores, and a second lane only adds
// switching.
int hash_lanes() {
    return std::thread::hardware_concurrency() >= 4 ? 2 : 1;
}

class Fetcher {
public:
    Fetcher(Connection& conn, const FetchArgs& a) : conn_(conn), a_(a), dir_(a.out) {
        load_state();
    }

    // Fetches every complete file of `m` not held yet. Returns the number of files that could
    // not be fetched this round (refused as changed or missing: asked again next round).
    int round(const Manifest& m);
    std::int64_t bytes() const { return bytes_; }
    int files() const { return files_; }

private:
    struct Active {
        FileEntry entry;
        int fd = -1;
        std::unique_ptr<Sha256> hash;
        std::int64_t resumed_from = 0;
    };
    void load_state();
    void save_state();
    // Saves the state when a file was verified more than a second ago and not saved since.
    void save_state_now_and_then();
    bool held(const FileEntry& e);
    std::int64_t prepare(Active& act);
    // The round's files: every complete file of `m` not held yet, each prepared (its .part
    // opened, resumed where it stopped) and added to `window`; the state saved once.
    std::vector<Active> open_round(const Manifest& m, protocol::TransferWindow& window);
    // Sends ChunkGet requests while the window and --limit-rate allow; `req_file` maps each
    // request id to its file.
    void request_chunks(protocol::TransferWindow& window, const std::vector<Active>& active,
                        std::map<std::uint64_t, std::size_t>& req_file);
    // Writes a received chunk at `offset` of the file's .part (all of it, retrying EINTR).
    static void write_chunk(const Active& act, std::int64_t offset, std::string_view data);
    static void close_files(std::vector<Active>& active);
    void complete(Active& act, const std::string& sha256, const std::string& job_state);
    void report(const json& line);

    Connection& conn_;
    const FetchArgs& a_;
    fs::path dir_;
    json state_;
    std::int64_t bytes_ = 0;
    int files_ = 0;
    std::chrono::steady_clock::time_point start_ = std::chrono::steady_clock::now();
    std::int64_t requested_bytes_ = 0;
    bool unsaved_ = false; // state_ has verified files the state file does not list yet
    std::chrono::steady_clock::time_point saved_at_ = std::chrono::steady_clock::now();
    fs::path made_dir_; // the folder prepare() made last (most files share one)
};

void Fetcher::load_state() {
    fs::create_directories(dir_);
    std::ifstream in(dir_ / kFetchState);
    if (in)
        state_ = json::parse(in, nullptr, false);
    if (!state_.is_object())
        state_ = json::object();
    if (state_.contains("job") && state_["job"] != a_.job && !a_.force) {
        throw UsageError(dir_.string() + " holds results of job " +
                         state_["job"].get<std::string>() +
                         "; choose another -o folder or pass --force");
    }
    if (state_.value("job", std::string()) != a_.job)
        state_ = json::object();
    state_["job"] = a_.job;
    if (!state_.contains("files"))
        state_["files"] = json::object();
    if (!state_.contains("parts"))
        state_["parts"] = json::object();
}

// Replaced atomically (temp name + rename), not fsynced: it must survive a killed fetch, and
// after a power cut the hashes catch whatever it claims wrongly.
void Fetcher::save_state() {
    const fs::path tmp = dir_ / (std::string(kFetchState) + ".tmp");
    {
        std::ofstream out(tmp, std::ios::trunc);
        out << state_.dump();
        if (!out)
            throw Error(ErrorCode::Io, tmp.string() + ": cannot write");
    }
    fs::rename(tmp, dir_ / kFetchState);
    unsaved_ = false;
    saved_at_ = std::chrono::steady_clock::now();
}

void Fetcher::save_state_now_and_then() {
    if (unsaved_ && std::chrono::steady_clock::now() - saved_at_ >= std::chrono::seconds(1))
        save_state();
}

void Fetcher::report(const json& line) {
    if (a_.json)
        std::cout << line.dump() << std::endl;
}

// A final file we verified earlier (or that hashes right now) is not fetched again.
bool Fetcher::held(const FileEntry& e) {
    const fs::path p = dir_ / e.path;
    std::error_code ec;
    const auto size = fs::file_size(p, ec);
    if (ec || std::int64_t(size) != e.size)
        return false;
    const auto& rec = state_["files"];
    if (rec.contains(e.path) && rec[e.path].value("sha256", std::string()) == e.sha256)
        return true;
    if (sha256_file(p) == e.sha256) {
        state_["files"][e.path] = {{"sha256", e.sha256}, {"size", e.size}};
        state_["parts"].erase(e.path);
        unsaved_ = true;
        return true;
    }
    return false;
}

// Opens "<name>.part": continued when it belongs to this version of the file, else emptied.
// Returns the bytes already held (their hash is in act.hash). Records the version the .part
// belongs to in state_ only: the caller saves the state before writing any byte to it.
std::int64_t Fetcher::prepare(Active& act) {
    const fs::path part = dir_ / (act.entry.path + ".part");
    if (part.parent_path() != made_dir_) {
        fs::create_directories(part.parent_path());
        made_dir_ = part.parent_path();
    }
    act.fd = ::open(part.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
    if (act.fd < 0)
        throw Error(ErrorCode::Io, part.string() + ": cannot open: " + std::strerror(errno));
    act.hash = std::make_unique<Sha256>();
    std::int64_t have = 0;
    auto& parts = state_["parts"];
    struct stat st {};
    if (::fstat(act.fd, &st) != 0)
        throw Error(ErrorCode::Io, part.string() + ": cannot stat: " + std::strerror(errno));
    if (parts.value(act.entry.path, std::string()) == act.entry.sha256) {
        have = std::min<std::int64_t>(st.st_size, act.entry.size);
        std::string buf(1 << 20, '\0');
        for (std::int64_t at = 0; at < have;) {
            const ssize_t n = ::pread(act.fd, buf.data(),
                                      std::size_t(std::min<std::int64_t>(have - at, 1 << 20)), at);
            if (n <= 0) {
                have = at;
                break;
            }
            act.hash->update(buf.data(), std::size_t(n));
            at += n;
        }
    }
    // Not truncated when it already has that length (a new, empty .part): on ext4 a truncate
    // makes close() start the writeback of the whole file (auto_da_alloc).
    if (std::int64_t(st.st_size) != have && ::ftruncate(act.fd, off_t(have)) != 0) {
        throw Error(ErrorCode::Io, part.string() + ": cannot truncate");
    }
    if (parts.value(act.entry.path, std::string()) != act.entry.sha256) {
        parts[act.entry.path] = act.entry.sha256; // saved by the caller before any byte is written
    }
    act.resumed_from = have;
    return have;
}

// `got`: the SHA-256 of the bytes received. Renames the .part into place when it is the
// manifest's; the state file lists the file from its next save on.
void Fetcher::complete(Active& act, const std::string& got, const std::string& job_state) {
    ::close(act.fd);
    act.fd = -1;
    const fs::path part = dir_ / (act.entry.path + ".part");
    if (got != act.entry.sha256) {
        fs::remove(part);
        state_["parts"].erase(act.entry.path);
        save_state();
        throw Error(ErrorCode::InvalidResult, act.entry.path +
                                                  ": the bytes received do not have the SHA-256 of "
                                                  "the manifest; fetch again");
    }
    if (state_["files"].contains(act.entry.path)) {
        // An older version is replaced: the state file must stop vouching for it first.
        state_["files"].erase(act.entry.path);
        save_state();
    }
    fs::rename(part, dir_ / act.entry.path);
    state_["parts"].erase(act.entry.path);
    state_["files"][act.entry.path] = {{"sha256", act.entry.sha256}, {"size", act.entry.size}};
    unsaved_ = true;
    save_state_now_and_then();
    ++files_;
    report({{"event", "fetched"},
            {"path", act.entry.path},
            {"size", act.entry.size},
            {"sha256", act.entry.sha256},
            {"resumed_from", act.resumed_from},
            {"job_state", job_state},
            {"time_ms",
             std::chrono::duration_cast<Ms>(std::chrono::system_clock::now().time_since_epoch())
                 .count()}});
    if (!a_.json && !isatty(STDERR_FILENO)) {
        std::cerr << "fetched " << act.entry.path << " (" << human_bytes(act.entry.size) << ")"
                  << std::endl;
    }
}

std::vector<Fetcher::Active> Fetcher::open_round(const Manifest& m,
                                                 protocol::TransferWindow& window) {
    std::vector<Active> active;
    try {
        for (const auto& e : m.files) {
            if (!e.complete || held(e))
                continue;
            Active act;
            act.entry = e;
            active.push_back(std::move(act));
            const std::int64_t have = prepare(active.back());
            window.add(e.path, e.size, have);
        }
        // One save for every .part of the round, before any byte is written to them.
        if (!active.empty() || unsaved_)
            save_state();
    } catch (...) {
        close_files(active);
        throw;
    }
    return active;
}

void Fetcher::request_chunks(protocol::TransferWindow& window, const std::vector<Active>& active,
                             std::map<std::uint64_t, std::size_t>& req_file) {
    while (true) {
        if (a_.limit_rate > 0) {
            const double elapsed =
                std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
            if (double(requested_bytes_) > a_.limit_rate * elapsed)
                break;
        }
        const auto r = window.next();
        if (!r)
            break;
        const auto& e = active[r->file].entry;
        const auto id = conn_.send(Type::ChunkGet, {{"job", a_.job},
                                                    {"path", e.path},
                                                    {"offset", r->offset},
                                                    {"length", r->length},
                                                    {"sha256", e.sha256}});
        req_file[id] = r->file;
        requested_bytes_ += r->length;
    }
}

void Fetcher::write_chunk(const Active& act, std::int64_t offset, std::string_view data) {
    std::size_t done = 0;
    while (done < data.size()) {
        const ssize_t n =
            ::pwrite(act.fd, data.data() + done, data.size() - done, off_t(offset) + off_t(done));
        if (n < 0 && errno == EINTR)
            continue;
        if (n < 0)
            throw Error(ErrorCode::Io,
                        act.entry.path + ".part: cannot write: " + std::strerror(errno));
        done += std::size_t(n);
    }
}

void Fetcher::close_files(std::vector<Active>& active) {
    for (auto& act : active) {
        if (act.fd >= 0)
            ::close(act.fd);
    }
}

int Fetcher::round(const Manifest& m) {
    protocol::TransferWindow window(a_.window, a_.chunk);
    std::vector<Active> active = open_round(m, window);
    int refused = 0;
    std::map<std::uint64_t, std::size_t> req_file; // request id → file
    const bool tty = !a_.json && isatty(STDERR_FILENO);
    const std::int64_t total = window.bytes_total();
    // Declared after `active`: joined before the hashes it uses go.
    Hasher hasher(hash_lanes(), std::size_t(a_.chunk) * kHashQueueChunks);
    const auto complete_hashed = [&](const std::vector<std::pair<std::size_t, std::string>>& done) {
        for (const auto& [f, sha] : done)
            complete(active[f], sha, m.state);
    };
    try {
        // Files already whole (empty, or a .part complete before a kill) finish at once.
        for (std::size_t i = 0; i < active.size(); ++i) {
            if (window.file_done(i))
                hasher.finish(i, active[i].hash.get());
        }
        while (!window.all_done()) {
            complete_hashed(hasher.take_done());
            // Ask for chunks while the window (and the rate limit) allows.
            request_chunks(window, active, req_file);
            const Ms wait = window.in_flight() > 0 ? Ms(20000) : Ms(50);
            auto in = conn_.receive_incoming(wait);
            const protocol::Message* msg = in ? &in->message : nullptr;
            if (!msg) {
                if (window.in_flight() == 0)
                    continue; // rate limit: time to ask again
                throw Unreachable("no chunk from dlsmd within 20 s");
            }
            const auto req = protocol::request_id_of(msg->header);
            const auto it = req ? req_file.find(*req) : req_file.end();
            if (it == req_file.end())
                continue; // a late reply of an earlier round
            const std::size_t f = it->second;
            req_file.erase(it);
            if (msg->type == Type::Error) {
                const std::string code = msg->header.value("code", std::string());
                if (code == "file_changed" || code == "no_such_file") {
                    ++refused; // the file changed or vanished: the next manifest says what it is
                               // now
                    window.abandon(f);
                    continue;
                }
                throw_remote(*msg);
            }
            if (msg->type != Type::Chunk || in->payloads() != 1)
                continue;
            const std::int64_t offset = msg->header.value("offset", std::int64_t(-1));
            const std::string_view data = in->payload(0); // straight from ZeroMQ's frame
            if (window.accept(f, offset, std::int64_t(data.size())) !=
                protocol::TransferWindow::Accept::Ok)
                continue;
            Active& act = active[f];
            write_chunk(act, offset, data);
            bytes_ += std::int64_t(data.size());
            hasher.add(f, act.hash.get(), std::move(in->frames.at(3))); // `data` views this frame
            if (tty) {
                std::fprintf(stderr, "\r\033[Kfetching %s / %s",
                             human_bytes(window.bytes_received()).c_str(),
                             human_bytes(total).c_str());
            }
            if (window.file_done(f))
                hasher.finish(f, act.hash.get());
        }
        complete_hashed(hasher.drain());
        if (unsaved_)
            save_state();
    } catch (...) {
        close_files(active);
        if (unsaved_) {
            try {
                save_state(); // best effort: what was verified is not hashed again next time
            } catch (const std::exception&) {
            }
        }
        if (tty)
            std::fprintf(stderr, "\n");
        throw;
    }
    close_files(active);
    if (tty && total > 0)
        std::fprintf(stderr, "\n");
    return refused;
}

void run_fetch(FetchArgs a) {
    protocol::check_job_id(a.job, "JOB");
    // Chunk frames (1 MiB each, `window` of them alive) stay in the heap: no mmap/munmap and
    // page faults per chunk.
    ::mallopt(M_MMAP_THRESHOLD, 4 << 20);
    ::mallopt(M_TRIM_THRESHOLD, 64 << 20);
    if (a.out.empty())
        a.out = a.job;
    Connection conn(a.server);
    conn.connect();
    Fetcher fetcher(conn, a);
    Backoff backoff;
    Manifest m;
    int quiet_rounds = 0;
    while (true) {
        try {
            m = get_manifest(conn, a.job);
            const int refused = fetcher.round(m);
            backoff.reset();
            if (m.final && refused == 0)
                break;
            if (!a.follow) {
                if (refused > 0 && ++quiet_rounds < 5)
                    continue; // a file changed under us: look again
                break;
            }
            // Wait for a new result file or a state change (events after the manifest's).
            std::int64_t after = m.events;
            while (true) {
                const auto r =
                    conn.call(Type::Events, {{"job", a.job}, {"after", after}, {"wait_ms", 10000}},
                              Ms(20000));
                bool relevant = false;
                for (const auto& ev : r.header.value("events", json::array())) {
                    const std::string t = ev.value("type", std::string());
                    relevant =
                        relevant || t == protocol::kEventResult || t == protocol::kEventState;
                }
                after = r.header.value("last", after);
                const auto js =
                    protocol::job_state_from_string(r.header.value("state", std::string()));
                if (relevant || (js && protocol::is_terminal(*js)))
                    break;
            }
        } catch (const Unreachable& e) {
            std::cerr << "dlsm: " << e.what() << "; reconnecting" << std::endl;
            backoff.wait();
            try {
                conn.reconnect();
            } catch (const Unreachable&) {
            }
        }
    }
    json done{{"event", "done"},          {"job", a.job},
              {"state", m.state},         {"files", fetcher.files()},
              {"bytes", fetcher.bytes()}, {"dir", a.out.string()}};
    if (!a.json) {
        std::cout << fmt::format("fetched {} file(s), {} into {} (job {})\n", fetcher.files(),
                                 human_bytes(fetcher.bytes()), a.out.string(), m.state);
    }
    const auto js = protocol::job_state_from_string(m.state);
    const bool over = js && protocol::is_terminal(*js);
    if (a.follow && !a.no_merge && fs::exists(a.out / "run.json")) {
        const MergeReport r = merge_results(a.out, MergeOptions{});
        done["merged"] = r.h5_path.string();
        done["merged_frames"] = r.merged_frames.size();
        if (!a.json) {
            std::cout << "merged " << r.merged_frames.size()
                      << " frame(s): " << r.xdmf_path.string() << "  (open in ParaView)\n";
        }
    }
    if (a.json)
        std::cout << done.dump() << std::endl;
    if (a.follow && over) {
        const int code = exit_code_of_state(m.state);
        if (code != 0)
            throw CommandExit(code);
    }
}

} // namespace

void add_fetch_command(CLI::App& app) {
    auto a = std::make_shared<FetchArgs>();
    auto* cmd = app.add_subcommand(
        "fetch", "download a job's result files (verified, resumable), also while it runs");
    cmd->add_option("JOB", a->job, "job id")->required()->check(job_id_check());
    cmd->add_option("-o,--output", a->out, "folder for the results (default ./JOB)");
    cmd->add_flag("--follow", a->follow, "keep fetching new files until the job ends, then merge");
    cmd->add_flag("--no-merge", a->no_merge, "with --follow: do not merge at the end");
    cmd->add_flag("--force", a->force, "use an output folder that holds another job's results");
    cmd->add_option("--window", a->window, "chunk requests in flight")
        ->check(CLI::Range(1, protocol::kMaxWindow));
    cmd->add_option("--chunk-size", a->chunk, "bytes per chunk request")
        ->check(CLI::Range(std::int64_t(4096), std::int64_t(protocol::kMaxChunkBytes)));
    cmd->add_option("--limit-rate", a->limit_rate,
                    "at most this many bytes per second (0: no limit)")
        ->check(CLI::Range(0.0, 1e12));
    cmd->add_flag("--json", a->json, "print one JSON line per file fetched and a final summary");
    add_server_options(*cmd, a->server);
    cmd->callback([a] { run_fetch(*a); });
}

} // namespace dlsm::client
