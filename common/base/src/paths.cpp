#include "dlsm/base/paths.hpp"

#include <sys/stat.h>
#include <unistd.h>

#include <cstdlib>
#include <system_error>

#include "dlsm/base/error.hpp"

namespace dlsm {

namespace fs = std::filesystem;

bool is_executable_file(const fs::path& path) {
    struct stat st {};
    return ::stat(path.c_str(), &st) == 0 && S_ISREG(st.st_mode) &&
           ::access(path.c_str(), X_OK) == 0;
}

std::optional<fs::path> find_in_path(std::string_view name) {
    if (name.find('/') != std::string_view::npos)
        return fs::path(name);
    const char* env = std::getenv("PATH");
    const std::string dirs = env ? env : "/usr/local/bin:/usr/bin:/bin";
    std::size_t start = 0;
    while (true) {
        const std::size_t end = dirs.find(':', start);
        const std::string dir =
            dirs.substr(start, end == std::string::npos ? std::string::npos : end - start);
        fs::path candidate = fs::path(dir.empty() ? "." : dir) / name;
        if (is_executable_file(candidate))
            return candidate;
        if (end == std::string::npos)
            return std::nullopt;
        start = end + 1;
    }
}

fs::path self_executable() {
    std::error_code ec;
    fs::path p = fs::read_symlink("/proc/self/exe", ec);
    if (ec)
        throw Error(ErrorCode::Io, "cannot find the running executable: " + ec.message());
    return p;
}

std::optional<fs::path> find_companion(std::string_view name, std::string_view build_dir) {
    std::error_code ec;
    // Without /proc the folder of the executable is unknown: PATH only.
    const fs::path self = fs::read_symlink("/proc/self/exe", ec);
    if (!ec) {
        const fs::path dir = self.parent_path();
        for (const fs::path& p : {dir / name, dir / ".." / build_dir / name}) {
            if (::access(p.c_str(), X_OK) == 0)
                return fs::weakly_canonical(p);
        }
    }
    return find_in_path(name);
}

} // namespace dlsm
