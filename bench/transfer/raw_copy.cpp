// The baseline of the transfer benchmark: the same files copied over one plain TCP connection,
// nothing else (no protocol, no hashing, no .part/rename). Built and run by run.sh.
//   raw_copy serve PORT_FILE FILE...   listen on 127.0.0.1:0, write the port to PORT_FILE, send
//                                      every FILE (name length, name, size, bytes) to the first
//                                      client, then exit
//   raw_copy fetch PORT OUT_DIR        receive the files into OUT_DIR; prints the bytes received
#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

namespace {

constexpr std::size_t kBuf = 1 << 20;

void die(const char* what) {
    std::perror(what);
    std::exit(1);
}

void write_all(int fd, const void* p, std::size_t n) {
    const char* c = static_cast<const char*>(p);
    while (n > 0) {
        const ssize_t k = ::write(fd, c, n);
        if (k <= 0)
            die("write");
        c += k;
        n -= std::size_t(k);
    }
}

bool read_all(int fd, void* p, std::size_t n) {
    char* c = static_cast<char*>(p);
    while (n > 0) {
        const ssize_t k = ::read(fd, c, n);
        if (k == 0)
            return false;
        if (k < 0)
            die("read");
        c += k;
        n -= std::size_t(k);
    }
    return true;
}

int serve(const char* port_file, int nfiles, char** files) {
    const int ls = ::socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    if (::bind(ls, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0 || ::listen(ls, 1) != 0)
        die("bind");
    socklen_t len = sizeof a;
    ::getsockname(ls, reinterpret_cast<sockaddr*>(&a), &len);
    { std::ofstream(port_file) << ntohs(a.sin_port) << "\n"; }
    const int s = ::accept(ls, nullptr, nullptr);
    if (s < 0)
        die("accept");
    std::vector<char> buf(kBuf);
    for (int i = 0; i < nfiles; ++i) {
        const std::string name =
            std::filesystem::path(files[i]).filename().string() + "." + std::to_string(i);
        const int fd = ::open(files[i], O_RDONLY);
        if (fd < 0)
            die(files[i]);
        const std::uint64_t size = std::filesystem::file_size(files[i]);
        const std::uint32_t nlen = std::uint32_t(name.size());
        write_all(s, &nlen, sizeof nlen);
        write_all(s, name.data(), name.size());
        write_all(s, &size, sizeof size);
        ssize_t k;
        while ((k = ::read(fd, buf.data(), buf.size())) > 0)
            write_all(s, buf.data(), std::size_t(k));
        ::close(fd);
    }
    ::close(s);
    return 0;
}

int fetch(int port, const char* out_dir) {
    const int s = ::socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_port = htons(std::uint16_t(port));
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    if (::connect(s, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0)
        die("connect");
    std::vector<char> buf(kBuf);
    std::uint64_t total = 0;
    std::uint32_t nlen = 0;
    while (read_all(s, &nlen, sizeof nlen)) {
        std::string name(nlen, '\0');
        std::uint64_t size = 0;
        read_all(s, name.data(), nlen);
        read_all(s, &size, sizeof size);
        const int fd =
            ::open((std::string(out_dir) + "/" + name).c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
        if (fd < 0)
            die("open");
        for (std::uint64_t left = size; left > 0;) {
            const std::size_t n = std::size_t(std::min<std::uint64_t>(left, buf.size()));
            if (!read_all(s, buf.data(), n))
                die("short");
            write_all(fd, buf.data(), n);
            left -= n;
        }
        ::close(fd);
        total += size;
    }
    std::printf("%llu\n", static_cast<unsigned long long>(total));
    return 0;
}

} // namespace

int main(int argc, char** argv) {
    if (argc >= 3 && std::strcmp(argv[1], "serve") == 0)
        return serve(argv[2], argc - 3, argv + 3);
    if (argc == 4 && std::strcmp(argv[1], "fetch") == 0)
        return fetch(std::atoi(argv[2]), argv[3]);
    std::fprintf(stderr, "usage: raw_copy serve PORT_FILE FILE... | raw_copy fetch PORT OUT_DIR\n");
    return 2;
}
