// Key lists (common/curve_keys.hpp): STATE_DIR/authorized_clients and CONFIG_DIR/known_daemons.
// A key's Z85 text may begin with '-' (an option to a command line); never with '#' (a comment):
// the first of its five-digit groups encodes 4 bytes, so its first digit is at most 82.
#include <fstream>

#include <catch2/catch.hpp>

#include "../support/temp_dir.hpp"
#include "dlsm/base/error.hpp"
#include "dlsm/protocol/curve_keys.hpp"

using dlsm::KeyEntry;

namespace {
// A real public key beginning with `first`.
std::string key_starting(char first) {
    std::string k;
    do {
        k = dlsm::make_curve_key_pair().public_key;
    } while (k[0] != first);
    return k;
}
} // namespace

TEST_CASE("key lists: entries whose key begins with '-' are kept; comments skipped", "[keys]") {
    TempDir tmp("keys");
    const auto file = tmp.path / "authorized_clients";
    const std::string plain_key = key_starting('a'), dash_key = key_starting('-');
    { std::ofstream(file) << "# a comment\n   # an indented comment\n\n#\n"; }
    dlsm::append_key_list(file, {plain_key, "alice"});
    dlsm::append_key_list(file, {dash_key, "bob"});
    const auto list = dlsm::load_key_list(file);
    REQUIRE(list.size() == 2);
    CHECK(list[0].key == plain_key);
    CHECK(list[0].name == "alice");
    CHECK(list[1].key == dash_key);
    CHECK(list[1].name == "bob");
}

TEST_CASE("key lists: a malformed line is refused naming the file, the line and the value",
          "[keys]") {
    TempDir tmp("keys");
    const auto file = tmp.path / "authorized_clients";
    { std::ofstream(file) << "# fine\nnot-a-key alice\n"; }
    try {
        dlsm::load_key_list(file);
        FAIL("a malformed line was accepted");
    } catch (const dlsm::Error& e) {
        const std::string what = e.what();
        CHECK(what.find(file.string() + ":2") != std::string::npos);
        CHECK(what.find("\"not-a-key\"") != std::string::npos);
    }
    { std::ofstream(file) << key_starting('a') << " two names\n"; }
    CHECK_THROWS_WITH(dlsm::load_key_list(file), Catch::Contains("one name, no spaces"));
    { std::ofstream(file) << key_starting('a') << "\n"; }
    CHECK_THROWS_WITH(dlsm::load_key_list(file), Catch::Contains("expected `KEY NAME`"));
}
