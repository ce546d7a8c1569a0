// make_sample_results DIR: writes a small synthetic results folder (2 ranks, 6×4×3 = 72
// particles, 3 frames at t = 0, 0.25, 0.5 s, every field; sample_results.hpp) into DIR and
// merges it (merge_results, no PNGs) into DIR/merged. Used by the ParaView test
// (check_xdmf.py) as its fixture. DIR must not exist, be empty, or be a results folder this
// program wrote before (it is then replaced).
#include <cstdio>
#include <exception>
#include <filesystem>
#include <fstream>
#include <string>

#include "dlsm/base/error.hpp"
#include "dlsm/collector/collector.hpp"
#include "sample_results.hpp"

namespace fs = std::filesystem;

int main(int argc, char** argv) {
    if (argc != 2) {
        std::fprintf(stderr, "usage: make_sample_results DIR\n");
        return 2;
    }
    const fs::path dir = fs::absolute(argv[1]);
    try {
        if (fs::exists(dir) && !fs::is_empty(dir)) {
            if (!fs::exists(dir / "make_sample_results.stamp")) {
                std::fprintf(stderr,
                             "make_sample_results: %s exists and was not written by "
                             "make_sample_results: refusing to replace it\n",
                             dir.c_str());
                return 2;
            }
            fs::remove_all(dir);
        }
        fs::create_directories(dir);
        std::ofstream(dir / "make_sample_results.stamp") << "written by make_sample_results\n";

        dlsm::sample::Spec spec;
        spec.nranks = 2;
        dlsm::sample::write(dir, spec);
        dlsm::MergeOptions options;
        options.plots = false;
        const dlsm::MergeReport report = dlsm::merge_results(dir, options);
        std::printf("merged %zu frames of %lld particles into %s\n", report.merged_frames.size(),
                    static_cast<long long>(report.particles), report.xdmf_path.c_str());
        if (report.merged_frames.size() != 3 || !report.missing_frames.empty()) {
            std::fprintf(stderr, "make_sample_results: expected 3 merged frames\n");
            return 1;
        }
    } catch (const std::exception& e) {
        std::fprintf(stderr, "make_sample_results: %s\n", e.what());
        return 1;
    }
    return 0;
}
