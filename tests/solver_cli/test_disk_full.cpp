// dlsm-solve on a full disk (issue 27, finding 4 b and c): the results folder is a small tmpfs
// mounted by the test (as root, as in CI). A write of history.csv, progress.jsonl or run.json
// that fails ends the run with kSolveFailed and a message naming the file and the system's
// reason, never a signal, and never a run reported completed that lost rows.
//
// The first cases' model writes frames only at steps 0 and N (frame_interval 0), and the disk is
// filled after frame 0; the last case fills the disk with frames (finding 4a): the frame writer
// and dlsm merge fail with the file's name and errno, never with SIGSEGV in HDF5's clean-up at
// exit (libhdf5 1.10 crashes closing again a file whose close failed).
#include <catch2/catch.hpp>

#include <sys/mount.h>
#include <sys/wait.h>

#include <cerrno>
#include <cstring>
#include <fstream>

#include <nlohmann/json.hpp>

#include "../support/process.hpp"
#include "dlsm/base/solver_exit.hpp"
#include "dlsm/results/result_files.hpp"

namespace fs = std::filesystem;
using dlsm::test::Process;

namespace {

const std::string kSolve = DLSM_SOLVE_EXE;
const std::string kCli = DLSM_CLI_EXE;
const std::string kMpirun = DLSM_MPIRUN;

// A tmpfs of `size` (mount(8)'s syntax, "4m") on `dir` for the guard's lifetime.
struct Tmpfs {
    fs::path dir;
    Tmpfs(const fs::path& d, const std::string& size) : dir(d) {
        fs::create_directories(dir);
        const std::string opts = "size=" + size;
        if (::mount("tmpfs", dir.c_str(), "tmpfs", 0, opts.c_str()) != 0)
            FAIL("mount tmpfs on " << dir << ": " << std::strerror(errno));
    }
    Tmpfs(const Tmpfs&) = delete;
    Tmpfs& operator=(const Tmpfs&) = delete;
    ~Tmpfs() { ::umount2(dir.c_str(), MNT_DETACH); }
};

// A brittle bar that runs long enough to fill the disk under it: a history row every step and a
// progress line every 20 steps, frames at the first and the last step only.
fs::path make_long_bar(const fs::path& dir) {
    fs::path model = dir / "bar";
    REQUIRE(dlsm::test::run({kCli, "model", "box", "--cells", "4", "4", "8", "--spacing", "1e-3",
                             "--strain-rate", "20", "--steps", "200000", "-o", model.string()},
                            dir / "build") == 0);
    std::ifstream in(model / "model.json");
    nlohmann::json j = nlohmann::json::parse(in);
    j["output"]["frame_interval"] = 0;
    j["output"]["history_interval"] = 1;
    j["output"]["progress_interval"] = 20;
    j["output"]["checkpoint_interval"] = 0;
    std::ofstream(model / "model.json") << j.dump(2);
    return model;
}

// Writes `path` until the file system is full (ENOSPC); the file is left in place.
void fill_disk(const fs::path& path) {
    std::FILE* f = std::fopen(path.c_str(), "wb");
    REQUIRE(f != nullptr);
    std::setvbuf(f, nullptr, _IONBF, 0);
    const std::string block(4096, 'x');
    while (std::fwrite(block.data(), 1, block.size(), f) == block.size()) {
    }
    const int err = errno;
    std::fclose(f);
    REQUIRE(err == ENOSPC);
}

std::size_t lines_of(const fs::path& p) {
    const std::string text = Process::slurp(p);
    return std::size_t(std::count(text.begin(), text.end(), '\n'));
}

// mpirun started on `model` with the results in `res` (progress lines on `log`.out).
Process start(int np, const fs::path& model, const fs::path& res, const fs::path& log) {
    return dlsm::test::spawn({kMpirun, "-np", std::to_string(np), "--oversubscribe", kSolve,
                              model.string(), "-o", res.string(), "--threads", "1"},
                             log, dlsm::test::mpi_env());
}

// The process's exit status once it has ended (as Process::wait), or nothing while it runs.
std::optional<int> poll(Process& p) {
    int status = 0;
    if (::waitpid(p.pid, &status, WNOHANG) != p.pid)
        return std::nullopt;
    p.pid = -1;
    return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
}

// history.csv holds whole rows only, one per step from step 0 on (history_interval 1); its
// number of rows.
std::size_t check_history(const fs::path& file) {
    const std::string text = Process::slurp(file);
    REQUIRE(!text.empty());
    CHECK(text.back() == '\n'); // no partial last line
    std::istringstream in(text);
    std::string header, line;
    std::getline(in, header);
    const auto columns = std::count(header.begin(), header.end(), ',');
    std::size_t rows = 0;
    while (std::getline(in, line)) {
        INFO("row " << rows << ": " << line);
        REQUIRE(std::count(line.begin(), line.end(), ',') == columns);
        REQUIRE(std::stoll(line.substr(0, line.find(','))) == std::int64_t(rows));
        ++rows;
    }
    return rows;
}

} // namespace

TEST_CASE("a disk that fills during the run fails it with the file's name and errno",
          "[cli][disk-full]") {
    TempDir tmp("disk-full");
    const fs::path model = make_long_bar(tmp.path);
    const Tmpfs disk(tmp.path / "disk", "4m");
    const fs::path res = disk.dir / "res";
    Process p = start(1, model, res, tmp.path / "run");
    // The step loop runs (a progress line, frame 0 written), then the disk fills and stays full
    // until the run has ended.
    REQUIRE(dlsm::test::wait_for([&] { return lines_of(p.out) >= 2; }, std::chrono::seconds(120)));
    fill_disk(disk.dir / "filler");
    std::optional<int> status;
    const bool ended = dlsm::test::wait_for([&] { return (status = poll(p)).has_value(); },
                                            std::chrono::seconds(120));
    if (!ended) {
        kill(p.pid, SIGKILL);
        p.wait();
    }
    REQUIRE(ended);
    const std::string err = p.stderr_text();
    INFO(err);
    CHECK(*status == dlsm::kSolveFailed); // not 134 (abort) or 139 (segfault), not 0
    const bool names_file = err.find((res / "history.csv").string()) != std::string::npos ||
                            err.find((res / "progress.jsonl").string()) != std::string::npos;
    CHECK(names_file);
    CHECK(err.find("No space left on device") != std::string::npos);
    // run.json is rewritten on the full disk in the room .reserve kept for it: "failed", and why.
    fs::remove(disk.dir / "filler");
    const auto manifest = dlsm::read_run_manifest(res);
    CHECK(manifest.status == dlsm::RunStatus::Failed);
    CHECK(manifest.message.value_or("").find("No space left on device") != std::string::npos);
    check_history(res / "history.csv");
}

TEST_CASE("a disk full for a moment fails the run; history.csv keeps only whole rows",
          "[cli][disk-full]") {
    TempDir tmp("disk-transient");
    const fs::path model = make_long_bar(tmp.path);
    const Tmpfs disk(tmp.path / "disk", "4m");
    const fs::path res = disk.dir / "res";
    Process p = start(2, model, res, tmp.path / "run");
    REQUIRE(dlsm::test::wait_for([&] { return lines_of(p.out) >= 2; }, std::chrono::seconds(120)));
    // The disk is full while the run goes on for 400 more steps (20 progress lines on stdout,
    // which is not on the tmpfs) or until the run has ended, whichever comes first; then freed.
    fill_disk(disk.dir / "filler");
    const std::size_t before = lines_of(p.out);
    std::optional<int> status;
    REQUIRE(dlsm::test::wait_for(
        [&] { return (status = poll(p)).has_value() || lines_of(p.out) >= before + 20; },
        std::chrono::seconds(120)));
    fs::remove(disk.dir / "filler");
    if (!status) {
        const bool ended = dlsm::test::wait_for([&] { return (status = poll(p)).has_value(); },
                                                std::chrono::seconds(300));
        if (!ended) {
            kill(p.pid, SIGKILL);
            p.wait();
        }
        REQUIRE(ended);
    }
    const std::string err = p.stderr_text();
    INFO(err);
    const auto manifest = dlsm::read_run_manifest(res);
    const std::size_t rows = check_history(res / "history.csv");
    // Never "completed" with rows missing; what is preferred: the run failed, and says why.
    if (manifest.status == dlsm::RunStatus::Completed)
        CHECK(std::int64_t(rows) == manifest.steps);
    CHECK(*status == dlsm::kSolveFailed);
    CHECK(manifest.status == dlsm::RunStatus::Failed);
    CHECK(manifest.message.value_or("").find("No space left on device") != std::string::npos);
    CHECK(err.find("No space left on device") != std::string::npos);
}

TEST_CASE("frames that fill the disk fail the run and the merge with exit 1, not a signal",
          "[cli][disk-full]") {
    TempDir tmp("disk-frames");
    fs::path model = tmp.path / "bar";
    // Frames of ~850 kB (16,000 particles) against a run.json of 3 kB: the write that finds the
    // disk full is almost always a frame's, whose failed HDF5 close used to crash at exit.
    REQUIRE(dlsm::test::run({kCli, "model", "box", "--cells", "20", "20", "40", "--spacing", "1e-3",
                             "--steps", "100000", "-o", model.string()},
                            tmp.path / "build") == 0);
    {
        std::ifstream in(model / "model.json");
        nlohmann::json j = nlohmann::json::parse(in);
        j["output"]["frame_interval"] = 200;
        j["output"]["checkpoint_interval"] = 0;
        std::ofstream(model / "model.json") << j.dump(2);
    }
    const Tmpfs disk(tmp.path / "disk", "6m");
    const fs::path res = disk.dir / "res";
    for (const int np : {1, 2}) {
        DYNAMIC_SECTION(np << " rank(s)") {
            Process p = start(np, model, res, tmp.path / ("run" + std::to_string(np)));
            const int status = p.wait();
            const std::string err = p.stderr_text();
            INFO(err);
            CHECK(status == dlsm::kSolveFailed); // not 139 (SIGSEGV at exit)
            // (a frame, or run.json rewritten after a frame: whichever the disk refuses first)
            CHECK(err.find(res.string() + "/") != std::string::npos);
            CHECK(err.find("No space left on device") != std::string::npos);
            CHECK(err.find("errno =") == std::string::npos); // HDF5's raw description, shortened
            const auto manifest = dlsm::read_run_manifest(res);
            CHECK(manifest.status == dlsm::RunStatus::Failed);
            CHECK(manifest.message.value_or("").find("No space left on device") !=
                  std::string::npos);
            // run.json said so although the run had filled the disk: .reserve's room was used.
            CHECK(!fs::exists(res / ".reserve"));
            // The merged file (> 1 MB) cannot be written in the room left (< 300 kB) either.
            Process merge = dlsm::test::spawn({kCli, "merge", res.string(), "--no-plots"},
                                              tmp.path / ("merge" + std::to_string(np)));
            const int merged = merge.wait();
            INFO(merge.stderr_text());
            CHECK(merged == 1);
            CHECK(merge.stderr_text().find("No space left on device") != std::string::npos);
            CHECK(!fs::exists(res / "merged" / "results.h5"));
            fs::remove_all(res);
        }
    }
}
