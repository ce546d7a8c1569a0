// The helpers of dlsm_base that every part shares (one of each): child processes (process.hpp),
// finding programs (paths.hpp), hex (hex.hpp), time stamps (time.hpp), atomic files
// (atomic_file.hpp), quoting (untrusted_text.hpp); and dlsm_protocol's endpoint.hpp.
#include <fcntl.h>
#include <signal.h>
#include <sys/stat.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <fstream>
#include <optional>
#include <regex>
#include <sstream>
#include <string>

#include <catch2/catch.hpp>

#include "../support/temp_dir.hpp"
#include "dlsm/base/atomic_file.hpp"
#include "dlsm/base/error.hpp"
#include "dlsm/base/hash.hpp"
#include "dlsm/base/hex.hpp"
#include "dlsm/base/paths.hpp"
#include "dlsm/base/process.hpp"
#include "dlsm/base/time.hpp"
#include "dlsm/base/untrusted_text.hpp"
#include "dlsm/protocol/endpoint.hpp"

namespace fs = std::filesystem;
using Catch::Matchers::Contains;

namespace {

std::string read_all(const fs::path& p) {
    std::ifstream in(p, std::ios::binary);
    std::stringstream s;
    s << in.rdbuf();
    return s.str();
}

void write_text(const fs::path& p, const std::string& text) {
    std::ofstream(p, std::ios::binary) << text;
}

// A test program: the helpers never use a shell, the tests use /bin/sh as one program among
// others.
dlsm::SpawnOptions sh(const std::string& script) {
    dlsm::SpawnOptions o;
    o.argv = {"/bin/sh", "-c", script};
    return o;
}

std::string read_fd(int fd) {
    std::string out;
    char buf[256];
    ssize_t n;
    while ((n = ::read(fd, buf, sizeof buf)) > 0)
        out.append(buf, std::size_t(n));
    return out;
}

// Sets an environment variable for the scope of the object, restoring it after.
struct ScopedEnv {
    std::string name;
    std::optional<std::string> old;
    ScopedEnv(std::string n, const char* value) : name(std::move(n)) {
        if (const char* v = std::getenv(name.c_str()))
            old = v;
        if (value)
            ::setenv(name.c_str(), value, 1);
        else
            ::unsetenv(name.c_str());
    }
    ~ScopedEnv() {
        if (old)
            ::setenv(name.c_str(), old->c_str(), 1);
        else
            ::unsetenv(name.c_str());
    }
};

} // namespace

TEST_CASE("run_captured: output of stdout and stderr together, exit status", "[base][process]") {
    auto o = sh("echo out; echo err >&2; printf 'tail \\n\\n'; exit 3");
    o.out = dlsm::Stdio::pipe();
    o.err = dlsm::Stdio::as_stdout();
    const dlsm::Captured c = dlsm::run_captured(o);
    CHECK(c.output == "out\nerr\ntail");
    CHECK_FALSE(c.timed_out);
    CHECK(c.exit_status() == 3);

    SECTION("stderr only, capped") {
        auto e = sh("echo out; printf '0123456789' >&2");
        e.err = dlsm::Stdio::pipe();
        const dlsm::Captured r = dlsm::run_captured(e, {4, {}});
        CHECK(r.output == "0123");
        CHECK(r.exit_status() == 0);
    }
    SECTION("killed by a signal: 128 + signal") {
        auto k = sh("kill -TERM $$");
        k.out = dlsm::Stdio::pipe();
        const dlsm::Captured r = dlsm::run_captured(k);
        CHECK(WIFSIGNALED(r.wait_status));
        CHECK(r.exit_status() == 128 + SIGTERM);
    }
}

TEST_CASE("run_captured: a child past its timeout is killed", "[base][process]") {
    dlsm::SpawnOptions o;
    o.argv = {"sleep", "30"};
    o.err = dlsm::Stdio::pipe();
    const auto t0 = std::chrono::steady_clock::now();
    const dlsm::Captured c = dlsm::run_captured(o, {1024, std::chrono::milliseconds(200)});
    const auto took = std::chrono::steady_clock::now() - t0;
    CHECK(c.timed_out);
    CHECK(WIFSIGNALED(c.wait_status));
    CHECK(WTERMSIG(c.wait_status) == SIGKILL);
    CHECK(took < std::chrono::seconds(10));
}

TEST_CASE("spawn: a missing program is a SpawnError naming it", "[base][process]") {
    dlsm::SpawnOptions o;
    o.argv = {"/nonexistent/dlsm-no-such-program"};
    try {
        dlsm::spawn(o);
        FAIL("spawn did not throw");
    } catch (const dlsm::SpawnError& e) {
        CHECK(e.code() == dlsm::ErrorCode::Io);
        CHECK(e.error_number() == ENOENT);
        CHECK(std::string(e.what()) ==
              "cannot start /nonexistent/dlsm-no-such-program: No such file or directory");
    }
    o.argv = {"dlsm-no-such-program-in-path"};
    CHECK_THROWS_AS(dlsm::spawn(o), dlsm::SpawnError);
    o.argv = {"true"};
    o.search_path = false; // "true" relative to the working folder: not there
    CHECK_THROWS_AS(dlsm::spawn(o), dlsm::SpawnError);
    o.argv.clear();
    CHECK_THROWS_AS(dlsm::spawn(o), dlsm::Error);
    o.argv = {"true"};
    o.search_path = true;
    o.work_dir = "/nonexistent/folder";
    CHECK_THROWS_AS(dlsm::spawn(o), dlsm::SpawnError);
    // run_captured reads one pipe: none, or two, is a caller's mistake (nothing started).
    o.work_dir.clear();
    CHECK_THROWS_AS(dlsm::run_captured(o), dlsm::Error);
    o.out = o.err = dlsm::Stdio::pipe();
    CHECK_THROWS_AS(dlsm::run_captured(o), dlsm::Error);
}

TEST_CASE("spawn: working folder, environment, files, pipes and a passed descriptor",
          "[base][process]") {
    TempDir tmp("base-spawn");
    SECTION("work_dir, env_add and stdout/stderr appended to files") {
        write_text(tmp.path / "out.txt", "before\n");
        auto o = sh("pwd; echo \"$DLSM_TEST_VALUE\"; echo oops >&2");
        o.work_dir = tmp.path;
        o.env_add = {"DLSM_TEST_VALUE=hello world"};
        o.out = dlsm::Stdio::file(tmp.path / "out.txt");
        o.err = dlsm::Stdio::file(tmp.path / "err.txt");
        const dlsm::Child c = dlsm::spawn(o);
        CHECK(dlsm::wait_exit_status(c.pid) == 0);
        CHECK(read_all(tmp.path / "out.txt") ==
              "before\n" + fs::canonical(tmp.path).string() + "\nhello world\n");
        CHECK(read_all(tmp.path / "err.txt") == "oops\n");
        struct stat st {};
        REQUIRE(::stat((tmp.path / "err.txt").c_str(), &st) == 0);
        CHECK((st.st_mode & 077) == 0);
    }
    SECTION("stdin and stdout through pipes") {
        dlsm::SpawnOptions o;
        o.argv = {"cat"};
        o.in = dlsm::Stdio::pipe();
        o.out = dlsm::Stdio::pipe();
        dlsm::Child c = dlsm::spawn(o);
        REQUIRE(c.in);
        REQUIRE(c.out);
        dlsm::write_all(c.in.get(), "ping\n", 5, "to cat");
        c.in.reset();
        CHECK(read_fd(c.out.get()) == "ping\n");
        CHECK(dlsm::wait_exit_status(c.pid) == 0);
    }
    SECTION("pass_fd becomes fd 3; other descriptors are closed") {
        dlsm::UniqueFd file(
            ::open((tmp.path / "fd3.txt").c_str(), O_WRONLY | O_CREAT | O_CLOEXEC, 0600));
        REQUIRE(file);
        // Not close-on-exec, yet not the child's: close_other_fds.
        dlsm::UniqueFd stray(::fcntl(file.get(), F_DUPFD, 50));
        REQUIRE(stray.get() >= 50);
        auto o = sh("echo via3 >&3; if [ -e /proc/self/fd/" + std::to_string(stray.get()) +
                    " ]; then echo stray-open; else echo stray-closed; fi");
        o.pass_fd = file.get();
        o.out = dlsm::Stdio::pipe();
        const dlsm::Captured r = dlsm::run_captured(o);
        CHECK(r.output == "stray-closed");
        CHECK(r.exit_status() == 0);
        CHECK(read_all(tmp.path / "fd3.txt") == "via3\n");
    }
    SECTION("a new process group; a new session") {
        dlsm::SpawnOptions o;
        o.argv = {"sleep", "30"};
        o.group = dlsm::ProcessGroup::NewGroup;
        const dlsm::Child g = dlsm::spawn(o);
        CHECK(::getpgid(g.pid) == g.pid);
        CHECK(::getsid(g.pid) == ::getsid(0));
        ::kill(g.pid, SIGKILL);
        CHECK(dlsm::wait_exit_status(g.pid) == 128 + SIGKILL);

        o.group = dlsm::ProcessGroup::NewSession;
        const dlsm::Child s = dlsm::spawn(o);
        CHECK(::getsid(s.pid) == s.pid);
        ::kill(s.pid, SIGKILL);
        CHECK(dlsm::wait_exit_status(s.pid) == 128 + SIGKILL);
        CHECK(dlsm::wait_exit_status(s.pid) == -1); // reaped already
    }
}

TEST_CASE("find_in_path, is_executable_file, self_executable, find_companion", "[base][paths]") {
    TempDir tmp("base-paths");
    const fs::path bin = tmp.path / "bin";
    fs::create_directories(bin / "dlsm-test-dir"); // a folder is not a program
    write_text(bin / "dlsm-test-prog", "#!/bin/sh\n");
    fs::permissions(bin / "dlsm-test-prog", fs::perms::owner_all);
    write_text(bin / "dlsm-test-plain", "not executable\n");
    fs::permissions(bin / "dlsm-test-plain", fs::perms::owner_read | fs::perms::owner_write);
    CHECK(dlsm::is_executable_file(bin / "dlsm-test-prog"));
    CHECK_FALSE(dlsm::is_executable_file(bin / "dlsm-test-dir"));
    CHECK_FALSE(dlsm::is_executable_file(bin / "missing"));
    {
        const ScopedEnv path("PATH", ("/nonexistent::" + bin.string()).c_str());
        CHECK(dlsm::find_in_path("dlsm-test-prog") == bin / "dlsm-test-prog");
        CHECK_FALSE(dlsm::find_in_path("dlsm-test-dir"));
        CHECK_FALSE(dlsm::find_in_path("missing-program"));
        // A name with a '/' is the caller's path, unchecked.
        CHECK(dlsm::find_in_path("./relative/prog") == fs::path("./relative/prog"));
    }
    {
        const ScopedEnv path("PATH", nullptr); // the default /usr/local/bin:/usr/bin:/bin
        const auto found = dlsm::find_in_path("sh");
        REQUIRE(found);
        CHECK(found->is_absolute());
    }
    const fs::path self = dlsm::self_executable();
    CHECK(self.is_absolute());
    CHECK(self.filename() == "test_base");
    // This test's own executable, "found" next to itself; a missing one nowhere.
    CHECK(dlsm::find_companion("test_base", "common") == fs::weakly_canonical(self));
    CHECK_FALSE(dlsm::find_companion("dlsm-no-such-companion", "common"));
}

TEST_CASE("hex: lower-case digits of bytes; random ids", "[base][hex]") {
    CHECK(dlsm::to_hex(std::string_view("\x00\x01\x7f\x80\xff", 5)) == "00017f80ff");
    CHECK(dlsm::to_hex("") == "");
    std::string s = "x";
    dlsm::append_hex(s, 0xab);
    CHECK(s == "xab");
    CHECK(dlsm::sha256_hex("abc") ==
          "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
    const std::string a = dlsm::random_hex(16), b = dlsm::random_hex(16);
    CHECK(a.size() == 32);
    CHECK(a.find_first_not_of("0123456789abcdef") == std::string::npos);
    CHECK(a != b);
    CHECK(dlsm::random_hex(0).empty());
}

TEST_CASE("time: UTC ISO-8601 in seconds and in milliseconds", "[base][time]") {
    CHECK(dlsm::utc_iso_seconds(0) == "1970-01-01T00:00:00Z");
    CHECK(dlsm::utc_iso_seconds(1798043472) == "2026-12-23T16:31:12Z");
    CHECK(dlsm::utc_iso_millis(1234) == "1970-01-01T00:00:01.234Z");
    CHECK(dlsm::utc_iso_millis(1798043472005) == "2026-12-23T16:31:12.005Z");
    const std::regex seconds(R"(\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ)");
    const std::regex millis(R"(\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\.\d{3}Z)");
    CHECK(std::regex_match(dlsm::utc_now_seconds(), seconds));
    CHECK(std::regex_match(dlsm::utc_now_millis(), millis));
    const std::int64_t ms = dlsm::unix_ms();
    CHECK(dlsm::utc_iso_millis(ms).substr(0, 19) == dlsm::utc_iso_seconds(ms / 1000).substr(0, 19));
}

TEST_CASE("write_file_atomic: mode, no replacing, no symbolic link for the temp file",
          "[base][atomic]") {
    TempDir tmp("base-atomic");
    const fs::path file = tmp.path / "f.json";
    dlsm::write_file_atomic(file, "one", {.mode = 0600});
    CHECK(read_all(file) == "one");
    struct stat st {};
    REQUIRE(::stat(file.c_str(), &st) == 0);
    CHECK((st.st_mode & 0777) == 0600);
    dlsm::write_file_atomic(file, "two", {.mode = 0600, .durable = false});
    CHECK(read_all(file) == "two");
    CHECK_FALSE(fs::exists(dlsm::temp_path_of(file)));

    try {
        dlsm::write_file_atomic(file, "three", {.replace = false});
        FAIL("an existing file was replaced");
    } catch (const dlsm::Error& e) {
        CHECK(std::string(e.what()) == file.string() + ": already exists (not replaced)");
    }
    CHECK(read_all(file) == "two");
    CHECK_FALSE(fs::exists(dlsm::temp_path_of(file)));
    dlsm::write_file_atomic(tmp.path / "new", "n", {.replace = false});
    CHECK(read_all(tmp.path / "new") == "n");

    // "<path>.tmp" a link to elsewhere: refused, the link's target untouched.
    write_text(tmp.path / "target", "keep");
    fs::create_symlink(tmp.path / "target", dlsm::temp_path_of(tmp.path / "g"));
    CHECK_THROWS_AS(dlsm::write_file_atomic(tmp.path / "g", "evil"), dlsm::Error);
    CHECK(read_all(tmp.path / "target") == "keep");
    CHECK_FALSE(fs::exists(tmp.path / "g"));

    CHECK_THROWS_WITH(dlsm::write_file_atomic(tmp.path / "no" / "such", "x"),
                      Contains("cannot create") && Contains("no/such.tmp"));
}

TEST_CASE("quoted: untrusted bytes in a message, cut and escaped", "[base][text]") {
    using dlsm::text::Escape;
    using dlsm::text::quoted;
    CHECK(quoted("a\"b\\c\x01", 40, Escape::NonPrintable) == "\"a\\x22b\\x5cc\\x01\"");
    CHECK(quoted("a\"b\\c\x01", 40, Escape::Controls) == "\"a\"b\\c\\x01\"");
    CHECK(quoted("\xc3\xa9\x7f", 40, Escape::NonPrintable) == "\"\\xc3\\xa9\\x7f\"");
    CHECK(quoted("\xc3\xa9\x7f", 40, Escape::Controls) == "\"\xc3\xa9\\x7f\"");
    CHECK(quoted("abcdef", 3, Escape::Controls) == "\"abc…\"");
    CHECK(quoted("abc", 3, Escape::Controls) == "\"abc\"");
}

TEST_CASE("endpoint: the default state folder; loopback endpoints", "[protocol][endpoint]") {
    using dlsm::protocol::default_state_dir;
    using dlsm::protocol::is_loopback_endpoint;
    {
        const ScopedEnv a("DLSM_STATE_DIR", "/x/state");
        CHECK(default_state_dir() == "/x/state");
    }
    {
        const ScopedEnv a("DLSM_STATE_DIR", nullptr);
        const ScopedEnv b("XDG_STATE_HOME", "/x/xdg");
        CHECK(default_state_dir() == "/x/xdg/dlsm");
        const ScopedEnv c("XDG_STATE_HOME", "");
        const ScopedEnv d("HOME", "/home/u");
        CHECK(default_state_dir() == "/home/u/.local/state/dlsm");
        const ScopedEnv e("HOME", nullptr);
        CHECK(default_state_dir() == "/tmp/.local/state/dlsm");
    }
    CHECK(is_loopback_endpoint("tcp://127.0.0.1:5555"));
    CHECK(is_loopback_endpoint("tcp://127.1.2.3:1"));
    CHECK(is_loopback_endpoint("tcp://[::1]:5555"));
    CHECK(is_loopback_endpoint("tcp://localhost:5555"));
    CHECK_FALSE(is_loopback_endpoint("tcp://10.0.0.1:5555"));
    CHECK_FALSE(is_loopback_endpoint("tcp://localhost.example.org:5555"));
    CHECK_FALSE(is_loopback_endpoint("ipc:///tmp/127.sock"));
}
