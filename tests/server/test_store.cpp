// The daemon's building blocks on their own: the journal (numbering, torn tail), the job store
// (durable records, unreadable ones left alone), opening beneath a folder, the upload receiver
// (resume, checksum), the result table (hash once) and the local launcher with its shepherd
// (the attempt's files, session sweep, "never started" vs "lost").
#include <fcntl.h>
#include <signal.h>
#include <sys/file.h>
#include <unistd.h>

#include <fstream>

#include <catch2/catch.hpp>

#include <limits>

#include "dlsm/base/hash.hpp"
#include "dlsm/protocol/protocol.hpp"
#include "job_store.hpp"
#include "journal.hpp"
#include "launcher.hpp"
#include "posix_util.hpp"
#include "support.hpp"
#include "transfer.hpp"

using namespace dlsm::server;
using dlsm::UniqueFd; // dlsm_base (fd.hpp)
using dlsm::itest::wait_until;
namespace fs = std::filesystem;
using nlohmann::json;

namespace {

void write(const fs::path& p, const std::string& s) {
    fs::create_directories(p.parent_path());
    std::ofstream(p, std::ios::binary) << s;
}

std::string read(const fs::path& p) {
    std::ifstream in(p, std::ios::binary);
    return {std::istreambuf_iterator<char>(in), {}};
}

} // namespace

TEST_CASE("the journal numbers events from 1 and cuts a torn last line", "[store]") {
    TempDir tmp("journal");
    const fs::path f = tmp.path / "events.jsonl";
    {
        Journal j(f);
        CHECK(j.last() == 0);
        CHECK(j.append({{"type", "state"}, {"state", "queued"}}) == 1);
        CHECK(j.append({{"type", "note"}, {"message", "x"}}) == 2);
        j.sync();
    }
    // A crash in the middle of a write leaves half a line.
    { std::ofstream(f, std::ios::app) << R"({"seq":3,"type":"prog)"; }
    Journal j(f);
    CHECK(j.last() == 2);
    CHECK(j.append({{"type", "note"}}) == 3);
    const auto evs = j.read(1, 10);
    REQUIRE(evs.size() == 2);
    CHECK(evs[0]["seq"] == 2);
    CHECK(evs[1]["seq"] == 3);
    CHECK(j.read(0, 1).size() == 1);
    CHECK(j.read(3, 10).empty());
    // Any `after` is safe: past the end (INT64_MAX, where after + 1 overflowed) and negative.
    CHECK(j.read(std::numeric_limits<std::int64_t>::max(), 10).empty());
    CHECK(j.read(4, 10).empty());
    CHECK(j.read(std::numeric_limits<std::int64_t>::min(), 10).size() == 3);
}

TEST_CASE("job records: created whole, saved durably, unreadable ones left alone", "[store]") {
    TempDir tmp("store");
    JobStore store(tmp.path);
    Job job;
    job.id = store.new_id();
    job.owner = "alice";
    job.client = "c";
    job.key = "k";
    job.spec.ranks = 2;
    job.files.push_back({"model.json", 3, std::string(64, 'a'), true});
    job.attempts.push_back(Attempt{});
    store.create(job);
    CHECK((fs::status(store.job_dir(job.id)).permissions() & fs::perms::all) ==
          fs::perms::owner_all);
    job.current().state = JobState::Queued;
    store.save(job);
    // A foreign folder and a broken record do not stop the others from loading.
    write(store.jobs_dir() / "0123456789ab" / "job.json", "{broken");
    write(store.jobs_dir() / ".new-aaaaaaaaaaaa" / "job.json", "{}"); // an interrupted create
    std::vector<std::string> problems;
    const auto jobs = store.load_all(problems);
    REQUIRE(jobs.size() == 1);
    CHECK(jobs[0].id == job.id);
    CHECK(jobs[0].owner == "alice");
    CHECK(jobs[0].state() == JobState::Queued);
    CHECK(problems.size() == 1);
    CHECK(fs::exists(store.jobs_dir() / "0123456789ab" / "job.json")); // never deleted
    CHECK(!fs::exists(store.jobs_dir() / ".new-aaaaaaaaaaaa"));
    // Idempotency records.
    store.save_key("alice", "c", "k2", {{"op", "cancel"}, {"job", job.id}});
    CHECK(store.find_key("alice", "c", "k2")->value("op", "") == "cancel");
    CHECK(!store.find_key("bob", "c", "k2"));
    store.remove(job.id);
    CHECK(!fs::exists(store.job_dir(job.id)));
}

TEST_CASE("open_beneath refuses '..', absolute paths and symbolic links", "[store][names]") {
    TempDir tmp("beneath");
    write(tmp.path / "jail" / "ok.txt", "ok");
    write(tmp.path / "secret.txt", "secret");
    fs::create_symlink(tmp.path / "secret.txt", tmp.path / "jail" / "link.txt");
    fs::create_directory_symlink(tmp.path, tmp.path / "jail" / "up");
    const UniqueFd jail = open_dir(tmp.path / "jail");
    UniqueFd ok(open_beneath(jail.get(), "ok.txt", O_RDONLY));
    CHECK(ok);
    for (const char* bad : {"../secret.txt", "link.txt", "up/secret.txt", "/etc/passwd"}) {
        INFO(bad);
        UniqueFd fd(open_beneath(jail.get(), bad, O_RDONLY));
        CHECK(!fd);
    }
}

TEST_CASE("an upload is received in chunks, verified, renamed, and resumed from its .part",
          "[store][transfer]") {
    TempDir tmp("upload");
    const fs::path input = tmp.path / "input";
    fs::create_directories(input);
    const std::string a(5000, 'a'), b = "hello";
    const std::vector<dlsm::protocol::FileEntry> files{
        {"sub/a.bin", 5000, dlsm::sha256_hex(a), true}, {"b.txt", 5, dlsm::sha256_hex(b), true}};
    {
        Upload up(input, files, 2, 1024);
        auto reqs = up.next_requests();
        REQUIRE(reqs.size() == 2); // the window
        CHECK(reqs[0]["offset"] == 0);
        CHECK(reqs[1]["offset"] == 1024);
        CHECK(up.accept("sub/a.bin", 0, a.substr(0, 1024)) == Upload::Result::Accepted);
        CHECK(up.accept("sub/a.bin", 1024, a.substr(1024, 1024)) == Upload::Result::Accepted);
        CHECK(up.accept("sub/a.bin", 1024, a.substr(1024, 1024)) ==
              Upload::Result::Ignored); // repeated
        CHECK(up.accept("nope", 0, "x") == Upload::Result::Ignored);
        // The client goes away here.
    }
    CHECK(fs::file_size(input / "sub" / "a.bin.part") == 2048);
    Upload up(input, files, 4, 1024);
    CHECK(up.received() == 2048); // resumed
    auto reqs = up.next_requests();
    REQUIRE(!reqs.empty());
    CHECK(reqs[0]["offset"] == 2048);
    while (!up.done()) {
        for (const auto& r : reqs) {
            const std::string path = r["path"];
            const std::int64_t off = r["offset"], len = r["length"];
            const std::string& src = path == "b.txt" ? b : a;
            REQUIRE(up.accept(path, off, src.substr(std::size_t(off), std::size_t(len))) ==
                    Upload::Result::Accepted);
        }
        reqs = up.next_requests();
    }
    CHECK(read(input / "sub" / "a.bin") == a);
    CHECK(read(input / "b.txt") == b);
    CHECK(!fs::exists(input / "b.txt.part"));

    // Bytes that are not the announced ones are refused.
    const fs::path input2 = tmp.path / "input2";
    fs::create_directories(input2);
    Upload bad(input2, {{"c.txt", 3, dlsm::sha256_hex("abc"), true}});
    bad.next_requests();
    CHECK(bad.accept("c.txt", 0, "abd") == Upload::Result::Mismatch);
    CHECK(bad.mismatch_path() == "c.txt");
    CHECK(!fs::exists(input2 / "c.txt"));
    CHECK(!fs::exists(input2 / "c.txt.part"));
}

TEST_CASE("result files: frames are complete at once, growing files at the end, hashed once",
          "[store][transfer]") {
    TempDir tmp("results");
    const fs::path r = tmp.path;
    write(r / "frames" / "frame_000000.rank_0000.h5", "frame");
    write(r / "frames" / "frame_000001.rank_0000.h5.tmp", "half");
    write(r / "run.json", "{}");
    write(r / "history.csv", "step,time\n");
    write(r / "checkpoint" / "latest.json", "{}");
    ResultTable t;
    auto changed = t.scan(r, false);
    REQUIRE(changed.size() == 3); // first seen: the frame (complete), two growing files (not)
    for (const auto& f : changed) {
        CHECK(f.complete == (f.path == "frames/frame_000000.rank_0000.h5"));
        if (f.complete)
            CHECK(f.sha256 == dlsm::sha256_hex("frame"));
        if (!f.complete)
            CHECK(f.sha256.empty());
    }
    write(r / "history.csv", "step,time\n1,2\n"); // grows: no event for that
    CHECK(t.scan(r, false).empty());              // nothing new: not hashed again
    auto m = t.manifest(r);
    CHECK(m.size() == 3);
    for (const auto& f : m) {
        CHECK(f.path.find("checkpoint") == std::string::npos);
        CHECK(f.path.find(".tmp") == std::string::npos);
        CHECK(f.complete == (f.path.rfind("frames/", 0) == 0));
    }
    changed = t.scan(r, true); // the attempt is over
    CHECK(changed.size() == 2);
    CHECK(t.find("run.json")->complete);
    CHECK(t.find("run.json")->sha256 == dlsm::sha256_hex("{}"));
    // Rebuilt from the journal's events: the same table without re-hashing.
    ResultTable u;
    for (const auto& f : changed)
        u.remember(to_event(f));
    u.remember(to_event(*t.find("frames/frame_000000.rank_0000.h5")));
    CHECK(u.scan(r, true).empty());
}

TEST_CASE("the shepherd: attempt files, a session of its own, nothing left behind",
          "[store][launcher]") {
    TempDir tmp("shepherd");
    auto backend = make_local_backend({dlsm::itest::kDaemon, "shepherd"});
    const fs::path dir = tmp.path / "attempt";
    fs::create_directories(dir);
    CHECK(backend->observe(dir).kind == Observation::Kind::NotStarted);

    // mpirun stands in as a shell that leaves an orphan behind and exits 0.
    LaunchSpec spec;
    spec.argv = {"/bin/sh", "-c", "sleep 300 & echo started; exit 0"};
    spec.attempt_dir = dir;
    spec.work_dir = tmp.path;
    spec.stdout_path = tmp.path / "out.log";
    spec.stderr_path = tmp.path / "err.log";
    backend->launch(spec);
    CHECK_THROWS(backend->launch(spec)); // the attempt holds its lock: never launched twice
    REQUIRE(wait_until([&] { return backend->observe(dir).kind == Observation::Kind::Exited; },
                       std::chrono::seconds(30)));
    const Observation ob = backend->observe(dir);
    CHECK(ob.exit.exit_code == 0);
    CHECK(ob.exit.leftovers_killed == 1); // the orphaned sleep was swept
    CHECK(ob.info.sid == ob.info.pid);    // the shepherd leads its own session
    CHECK(ob.info.sid != ::getsid(0));
    for (pid_t p : dlsm::itest::session_members(ob.info.sid))
        CHECK(p == ob.info.pid); // the shepherd, exiting
    CHECK(read(tmp.path / "out.log").find("started") != std::string::npos);
    CHECK_THROWS(backend->launch(spec)); // an attempt that ran is never launched again

    // kill_all on a running attempt leaves nothing; the shepherd records the signal.
    const fs::path dir2 = tmp.path / "attempt2";
    fs::create_directories(dir2);
    spec.attempt_dir = dir2;
    spec.argv = {"/bin/sh", "-c", "sleep 300 & sleep 300"};
    backend->launch(spec);
    REQUIRE(wait_until([&] { return backend->observe(dir2).kind == Observation::Kind::Running; },
                       std::chrono::seconds(30)));
    REQUIRE(
        wait_until([&] { return backend->processes(dir2).size() >= 2; }, std::chrono::seconds(30)));
    CHECK(backend->kill_all(dir2) >= 2);
    REQUIRE(wait_until([&] { return backend->observe(dir2).kind == Observation::Kind::Exited; },
                       std::chrono::seconds(30)));
    CHECK(backend->observe(dir2).exit.signal == SIGKILL);
    CHECK(backend->processes(dir2).empty());
}

TEST_CASE("an attempt whose shepherd vanished is lost; a held lock means starting",
          "[store][launcher]") {
    TempDir tmp("lost");
    auto backend = make_local_backend({dlsm::itest::kDaemon, "shepherd"});
    // A shepherd.json naming a process that is not the recorded one (pid 1 started at boot).
    const fs::path dir = tmp.path / "a";
    fs::create_directories(dir);
    write(dir / "shepherd.json", json{{"pid", ::getpid()},
                                      {"start_ticks", 1},
                                      {"sid", ::getpid()},
                                      {"boot_id", ""},
                                      {"mpirun_pid", 0},
                                      {"mpirun_pgid", 0}}
                                     .dump());
    CHECK(backend->observe(dir).kind == Observation::Kind::Lost);
    // No shepherd.json but the lock held: a shepherd is starting (not "never started").
    const fs::path dir2 = tmp.path / "b";
    fs::create_directories(dir2);
    UniqueFd lock(::open((dir2 / "shepherd.lock").c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0600));
    REQUIRE(::flock(lock.get(), LOCK_EX) == 0);
    CHECK(backend->observe(dir2).kind == Observation::Kind::Starting);
    lock.reset();
    CHECK(backend->observe(dir2).kind == Observation::Kind::NotStarted);
}
