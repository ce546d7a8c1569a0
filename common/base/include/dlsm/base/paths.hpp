#pragma once
// Finding programs (dlsm_base): in PATH, the running executable, and the project's programs
// beside it (installed layout: one bin/ folder; build tree: build/<part>/<program>).

#include <filesystem>
#include <optional>
#include <string>
#include <string_view>

namespace dlsm {

// A regular file we may execute.
bool is_executable_file(const std::filesystem::path& path);

// `name` itself (unchecked) if it contains a '/'; else the first PATH entry's `dir/name` that
// is an executable file (an empty entry is "."; no PATH: /usr/local/bin:/usr/bin:/bin).
// nullopt when none is.
std::optional<std::filesystem::path> find_in_path(std::string_view name);

// The absolute path of the running executable (/proc/self/exe). Throws Error(Io).
std::filesystem::path self_executable();

// The program `name` of this project: next to the running executable, else in
// `../<build_dir>/` beside it (canonical path, either), else find_in_path(name).
std::optional<std::filesystem::path> find_companion(std::string_view name,
                                                    std::string_view build_dir);

} // namespace dlsm
