#pragma once
// A fresh folder, removed with everything in it when the object goes out of scope:
// /tmp/dlsm-<tag>-XXXXXX (mkdtemp: unique across processes, so tests running in parallel under
// ctest -j never share one; under /tmp, not $TMPDIR, because ipc:// socket paths inside it are
// limited to 107 bytes).
#include <stdlib.h>

#include <filesystem>
#include <stdexcept>
#include <string>
#include <system_error>

struct TempDir {
    std::filesystem::path path;
    explicit TempDir(const std::string& tag) {
        std::string tmpl = "/tmp/dlsm-" + tag + "-XXXXXX";
        if (!::mkdtemp(tmpl.data()))
            throw std::runtime_error("mkdtemp failed for " + tmpl);
        path = tmpl;
    }
    TempDir(const TempDir&) = delete;
    TempDir& operator=(const TempDir&) = delete;
    ~TempDir() {
        std::error_code ec;
        std::filesystem::remove_all(path, ec);
    }
};
