#pragma once
// Loopback TCP ports for tests that must give a server a port number (sshd, Slurm): picked free
// at run time (bind 127.0.0.1:0, read the port back, release it), never fixed, so that tests in
// parallel never meet. A port is free only "a moment ago": the caller starts its server at once.
#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <stdexcept>
#include <vector>

namespace dlsm::test {

// `count` different ports (all held open while they are picked).
inline std::vector<int> free_tcp_ports(int count) {
    std::vector<int> fds, ports;
    const auto close_all = [&] {
        for (const int fd : fds)
            ::close(fd);
    };
    for (int i = 0; i < count; ++i) {
        const int fd = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
        if (fd < 0) {
            close_all();
            throw std::runtime_error("free_tcp_ports: socket failed");
        }
        fds.push_back(fd);
        sockaddr_in a{};
        a.sin_family = AF_INET;
        a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
        a.sin_port = 0;
        socklen_t len = sizeof a;
        if (::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0 ||
            ::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len) != 0) {
            close_all();
            throw std::runtime_error("free_tcp_ports: cannot bind 127.0.0.1:0");
        }
        ports.push_back(ntohs(a.sin_port));
    }
    close_all();
    return ports;
}

inline int free_tcp_port() {
    return free_tcp_ports(1).front();
}

} // namespace dlsm::test
