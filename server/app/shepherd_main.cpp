// dlsm-shepherd: the shepherd as a program of its own (launcher.hpp, shepherd.cpp), so that
// starting a job costs the exec of a small binary (libc and libstdc++ only).
//   dlsm-shepherd --attempt-dir DIR --lock-fd N -- PROGRAM ARGS...
// The same as the hidden `dlsmd shepherd …` subcommand.
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "launcher.hpp"

int main(int argc, char** argv) {
    std::string dir;
    int lock_fd = -1;
    std::vector<std::string> command;
    for (int i = 1; i < argc; ++i) {
        const std::string a = argv[i];
        if (a == "--attempt-dir" && i + 1 < argc) {
            dir = argv[++i];
        } else if (a == "--lock-fd" && i + 1 < argc) {
            lock_fd = std::atoi(argv[++i]);
        } else if (a == "--") {
            command.assign(argv + i + 1, argv + argc);
            break;
        } else {
            std::fprintf(stderr, "dlsm-shepherd: unexpected argument %s\n", argv[i]);
            return 2;
        }
    }
    if (dir.empty() || command.empty()) {
        std::fprintf(stderr,
                     "usage: dlsm-shepherd --attempt-dir DIR --lock-fd N -- PROGRAM ARGS...\n");
        return 2;
    }
    return dlsm::server::shepherd_main(dir, lock_fd, command);
}
