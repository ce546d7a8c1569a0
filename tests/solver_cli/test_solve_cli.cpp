// dlsm-solve as users run it (issues 3 and 4): under mpirun, from model folders built by the
// `dlsm` client. Restart continues bit-identically, SIGTERM leaves a usable checkpoint, a
// truncated checkpoint is refused, the domain cutter refuses to overwrite, merged results of a
// 4-rank run equal the serial run's, every builder's small model runs, and bad input gets a
// clear error and exit status 2.
#include <catch2/catch.hpp>

#include <cstring>
#include <fstream>
#include <map>
#include <set>
#include <sstream>

#include <nlohmann/json.hpp>

#include "../support/process.hpp"
#include "dlsm/base/solver_exit.hpp"
#include "dlsm/model/model_data.hpp"
#include "dlsm/results/checkpoint.hpp"
#include "dlsm/results/result_files.hpp"

namespace fs = std::filesystem;
using dlsm::test::Process;

namespace {

const std::string kSolve = DLSM_SOLVE_EXE;
const std::string kCli = DLSM_CLI_EXE;
const std::string kMpirun = DLSM_MPIRUN;
const std::string kH5diff = DLSM_H5DIFF;

int solve(int np, const fs::path& model, const fs::path& results, const fs::path& log,
          std::vector<std::string> extra = {}) {
    std::vector<std::string> argv{kMpirun,
                                  "-np",
                                  std::to_string(np),
                                  "--oversubscribe",
                                  kSolve,
                                  model.string(),
                                  "-o",
                                  results.string(),
                                  "-q",
                                  "--threads",
                                  "1"};
    argv.insert(argv.end(), extra.begin(), extra.end());
    return dlsm::test::run(argv, log, dlsm::test::mpi_env());
}

// A small brittle tension bar from the box builder, with JSON edits applied.
fs::path make_bar(const fs::path& dir, const std::string& name, const nlohmann::json& output,
                  std::int64_t steps, std::vector<std::string> extra = {}) {
    fs::path model = dir / name;
    std::vector<std::string> argv{kCli,
                                  "model",
                                  "box",
                                  "--cells",
                                  "6",
                                  "6",
                                  "12",
                                  "--spacing",
                                  "1e-3",
                                  "--strain-rate",
                                  "20",
                                  "--steps",
                                  std::to_string(steps),
                                  "-o",
                                  model.string()};
    argv.insert(argv.end(), extra.begin(), extra.end());
    REQUIRE(dlsm::test::run(argv, dir / (name + "-build")) == 0);
    std::ifstream in(model / "model.json");
    nlohmann::json j = nlohmann::json::parse(in);
    for (auto& [k, v] : output.items())
        j["output"][k] = v;
    std::ofstream(model / "model.json") << j.dump(2);
    return model;
}

// Every frame of two result folders: same ids, same bits (merged by global id).
void require_same_frames(const fs::path& a, const fs::path& b) {
    const auto ma = dlsm::read_run_manifest(a), mb = dlsm::read_run_manifest(b);
    REQUIRE(ma.frames.size() == mb.frames.size());
    for (const auto& f : ma.frames) {
        auto gather = [&](const fs::path& dir, int nranks) {
            std::map<std::int64_t, std::tuple<dlsm::Vec3, dlsm::Vec3, dlsm::Sym6, float>> all;
            for (int r = 0; r < nranks; ++r) {
                const auto fr = dlsm::read_frame_h5(dir / dlsm::frame_file_name(f.frame, r));
                for (std::size_t i = 0; i < fr.size(); ++i) {
                    all[fr.id[i]] = {fr.displacement[i], fr.velocity[i], fr.strain[i],
                                     fr.damage[i]};
                }
            }
            return all;
        };
        const auto fa = gather(a, ma.nranks), fb = gather(b, mb.nranks);
        INFO("frame " << f.frame);
        REQUIRE(fa.size() == fb.size());
        CHECK(fa == fb); // bit-exact comparison of doubles
    }
}

std::string slurp(const fs::path& p) {
    return Process::slurp(p);
}

} // namespace

TEST_CASE("restart from a checkpoint continues bit-identically", "[cli][restart]") {
    for (int np : {1, 4}) {
        TempDir tmp("restart");
        const fs::path model =
            make_bar(tmp.path, "bar", {{"checkpoint_interval", 300}, {"frame_interval", 200}}, 600);
        REQUIRE(solve(np, model, tmp.path / "a", tmp.path / "a") == dlsm::kSolveCompleted);
        // Run b: the same, then restarted from its checkpoint at step 300 (frames and history
        // rows after it are recomputed).
        REQUIRE(solve(np, model, tmp.path / "b", tmp.path / "b") == dlsm::kSolveCompleted);
        const auto idx = dlsm::read_checkpoint_index(tmp.path / "b");
        CHECK(idx.step == 300);
        CHECK(idx.nranks == np);
        REQUIRE(solve(np, model, tmp.path / "b", tmp.path / "b2", {"--restart"}) ==
                dlsm::kSolveCompleted);
        INFO(np << " ranks");
        require_same_frames(tmp.path / "a", tmp.path / "b");
        CHECK(slurp(tmp.path / "a" / "history.csv") == slurp(tmp.path / "b" / "history.csv"));
        CHECK(slurp(tmp.path / "b2.err").find("from step 300") != std::string::npos);
    }
}

namespace {
// Every file under `dir` with its bytes (a snapshot to compare a folder before and after).
std::map<std::string, std::string> folder_contents(const fs::path& dir) {
    std::map<std::string, std::string> out;
    for (const auto& e : fs::recursive_directory_iterator(dir)) {
        if (e.is_regular_file())
            out[fs::relative(e.path(), dir).string()] = slurp(e.path());
    }
    return out;
}
} // namespace

TEST_CASE("a restart on another rank count is refused before anything is written",
          "[cli][restart]") {
    TempDir tmp("restart-layout");
    const fs::path model =
        make_bar(tmp.path, "bar", {{"checkpoint_interval", 300}, {"frame_interval", 200}}, 600);
    const fs::path res = tmp.path / "res";
    REQUIRE(solve(2, model, res, tmp.path / "a") == dlsm::kSolveCompleted);
    const auto before = folder_contents(res);
    REQUIRE(before.count("frames/geometry.rank_0001.h5") == 1);
    for (int np : {1, 3}) {
        INFO(np << " ranks");
        const fs::path log = tmp.path / ("refused" + std::to_string(np));
        CHECK(solve(np, model, res, log, {"--restart"}) == dlsm::kSolveBadInput);
        CHECK(slurp(fs::path(log.string() + ".err")).find("restart with the same ranks") !=
              std::string::npos);
        // Nothing of the stored run changed: no geometry file rewritten or added.
        CHECK(folder_contents(res) == before);
    }
    // And the stored run still continues on its own layout.
    CHECK(solve(2, model, res, tmp.path / "b", {"--restart"}) == dlsm::kSolveCompleted);
}

TEST_CASE("a stop signal leaves a usable checkpoint; a truncated checkpoint is refused",
          "[cli][signal]") {
    TempDir tmp("signal");
    const fs::path model =
        make_bar(tmp.path, "bar", {{"progress_interval", 20}, {"frame_interval", 0}}, 40000);
    const fs::path res = tmp.path / "res";
    Process p = dlsm::test::spawn({kMpirun, "-np", "2", "--oversubscribe", kSolve, model.string(),
                                   "-o", res.string(), "--threads", "1"},
                                  tmp.path / "run", dlsm::test::mpi_env());
    // Wait for the step loop to be running (a progress line), then ask it to stop.
    REQUIRE(dlsm::test::wait_for(
        [&] {
            return fs::exists(res / "progress.jsonl") && fs::file_size(res / "progress.jsonl") > 0;
        },
        std::chrono::seconds(120)));
    // mpirun forwards SIGUSR1 to every rank (SIGTERM it would answer by killing them).
    kill(p.pid, SIGUSR1);
    const int status = p.wait();
    INFO(p.stderr_text());
    // Every rank exits with kSolveInterrupted; mpirun reports a failure status of its own, so
    // run.json is the authority (and the daemon reads it).
    CHECK(status != dlsm::kSolveCompleted);
    const auto manifest = dlsm::read_run_manifest(res);
    CHECK(manifest.status == dlsm::RunStatus::Interrupted);
    const auto idx = dlsm::read_checkpoint_index(res);
    CHECK(idx.step > 0);
    CHECK(idx.step < 40000);
    CHECK(idx.files.size() == 2);

    // A truncated checkpoint file: detected and refused, and the stored results stay.
    fs::resize_file(res / idx.files[1].name, fs::file_size(res / idx.files[1].name) / 2);
    const int refused = solve(2, model, res, tmp.path / "restart", {"--restart"});
    CHECK(refused != dlsm::kSolveCompleted);
    CHECK(slurp(tmp.path / "restart.err").find("truncated") != std::string::npos);
    CHECK(fs::exists(res / "history.csv"));
    CHECK(dlsm::read_run_manifest(res).status == dlsm::RunStatus::Interrupted);
}

TEST_CASE("a signalled dlsm-solve exits with the documented status", "[cli][signal]") {
    TempDir tmp("signal1");
    const fs::path model = make_bar(tmp.path, "bar", {{"progress_interval", 20}}, 40000);
    const fs::path res = tmp.path / "res";
    // Without mpirun (an MPI singleton), the status is the solver's own.
    Process p = dlsm::test::spawn({kSolve, model.string(), "-o", res.string(), "--threads", "1"},
                                  tmp.path / "run", dlsm::test::mpi_env());
    REQUIRE(dlsm::test::wait_for(
        [&] {
            return fs::exists(res / "progress.jsonl") && fs::file_size(res / "progress.jsonl") > 0;
        },
        std::chrono::seconds(120)));
    kill(p.pid, SIGTERM);
    CHECK(p.wait() == dlsm::kSolveInterrupted);
    CHECK(dlsm::read_run_manifest(res).status == dlsm::RunStatus::Interrupted);
    CHECK(dlsm::read_checkpoint_index(res).step > 0);
}

TEST_CASE("the domain cutter writes per-rank partitions and refuses to overwrite", "[cli][cut]") {
    TempDir tmp("cut");
    const fs::path model = make_bar(tmp.path, "bar", nlohmann::json::object(), 50);
    const auto cut = [&](std::vector<std::string> extra) {
        std::vector<std::string> argv{kSolve, "cut", model.string(), "--ranks", "4"};
        argv.insert(argv.end(), extra.begin(), extra.end());
        return dlsm::test::run(argv, tmp.path / "cut", dlsm::test::mpi_env());
    };
    REQUIRE(cut({"--decomp", "2x2x1"}) == 0);
    for (int r = 0; r < 4; ++r)
        CHECK(fs::exists(model / "partition/2x2x1" / ("rank_000" + std::to_string(r) + ".h5")));
    CHECK(cut({"--decomp", "2x2x1"}) == dlsm::kSolveBadInput);
    CHECK(slurp(tmp.path / "cut.err").find("--force") != std::string::npos);
    CHECK(cut({"--decomp", "2x2x1", "--force"}) == 0);
    // The solver uses it; after the model changes it refuses the stale partition.
    CHECK(solve(4, model, tmp.path / "r1", tmp.path / "r1", {"--decomp", "2x2x1"}) == 0);
    {
        std::ifstream in(model / "model.json");
        nlohmann::json j = nlohmann::json::parse(in);
        j["description"] = "changed";
        std::ofstream(model / "model.json") << j.dump(2);
    }
    CHECK(solve(4, model, tmp.path / "r2", tmp.path / "r2", {"--decomp", "2x2x1"}) ==
          dlsm::kSolveBadInput);
    CHECK(slurp(tmp.path / "r2.err").find("another version of the model") != std::string::npos);
    // Missing partitions are cut implicitly.
    CHECK(solve(2, model, tmp.path / "r3", tmp.path / "r3") == 0);
}

TEST_CASE("per-rank outputs hold every particle once; the 4-rank merge equals the serial one",
          "[cli][merge]") {
    TempDir tmp("merge");
    std::vector<std::string> material;
    SECTION("full DLSM (nu = 0.2)") {}
    // normal springs only: the step keeps no strain, frames compute it row by row
    SECTION("normal springs only (nu = 0.25)") {
        material = {"--nu", "0.25"};
    }
    const fs::path model = make_bar(tmp.path, "bar", {{"frame_interval", 150}}, 450, material);
    REQUIRE(solve(1, model, tmp.path / "serial", tmp.path / "serial") == 0);
    REQUIRE(solve(4, model, tmp.path / "par", tmp.path / "par", {"--decomp", "2x2x1"}) == 0);
    // Ownership: the geometry files of the 4 ranks partition the ids.
    std::set<std::int64_t> ids;
    std::size_t total = 0;
    for (int r = 0; r < 4; ++r) {
        const auto g = dlsm::read_geometry_h5(tmp.path / "par" / dlsm::geometry_file_name(r));
        total += g.size();
        ids.insert(g.id.begin(), g.id.end());
    }
    CHECK(total == ids.size());
    CHECK(std::int64_t(total) == dlsm::read_run_manifest(tmp.path / "par").particles);
    // ... and hold the model's reference geometry (written from the model before the solver
    // drops its positions): every rank's rows equal the particles file's, bit for bit.
    {
        const dlsm::Model m = dlsm::load_model(model);
        std::map<std::int64_t, std::size_t> row_of;
        for (std::size_t k = 0; k < m.data.particles.id.size(); ++k)
            row_of[m.data.particles.id[k]] = k;
        std::size_t checked = 0, differing = 0;
        for (int r = 0; r < 4; ++r) {
            const auto g = dlsm::read_geometry_h5(tmp.path / "par" / dlsm::geometry_file_name(r));
            for (std::size_t k = 0; k < g.size(); ++k) {
                const std::size_t at = row_of.at(g.id[k]);
                // bit for bit: NOLINTBEGIN(bugprone-suspicious-memory-comparison)
                differing +=
                    std::memcmp(&g.position[k], &m.data.particles.position[at],
                                sizeof(dlsm::Vec3)) != 0 ||
                    g.material[k] != m.data.particles.material[at] ||
                    std::memcmp(&g.volume[k], &m.data.particles.volume[at], sizeof(double)) != 0;
                // NOLINTEND(bugprone-suspicious-memory-comparison)
                ++checked;
            }
        }
        CHECK(checked == m.data.particles.id.size());
        CHECK(differing == 0);
    }
    for (const char* which : {"serial", "par"}) {
        REQUIRE(dlsm::test::run({kCli, "merge", (tmp.path / which).string(), "--no-plots"},
                                tmp.path / (std::string("merge-") + which)) == 0);
    }
    // h5diff compares every dataset exactly; only the provenance attribute nranks may differ.
    dlsm::test::run({kH5diff, "-v", (tmp.path / "serial/merged/results.h5").string(),
                     (tmp.path / "par/merged/results.h5").string()},
                    tmp.path / "h5diff");
    std::istringstream report(slurp(tmp.path / "h5diff.out"));
    std::string line, current;
    int datasets = 0, differing = 0;
    while (std::getline(report, line)) {
        if (line.rfind("dataset:", 0) == 0) {
            current = line;
            ++datasets;
        } else if (!current.empty() && line.find("differences found") != std::string::npos) {
            if (line.rfind("0 differences found", 0) != 0) {
                ++differing;
                UNSCOPED_INFO(current << ": " << line);
            }
            current.clear();
        }
    }
    CHECK(datasets >= 4 * 5 + 4); // 4 frames × 5 fields + the particle datasets
    CHECK(differing == 0);
    CHECK(slurp(tmp.path / "serial/merged/history.csv") ==
          slurp(tmp.path / "par/merged/history.csv"));
}

TEST_CASE("every builder's small model validates and runs a few hundred steps", "[cli][builders]") {
    TempDir tmp("builders");
    for (const char* builder :
         {"box", "brazilian-disc", "tbm-cutter", "uniaxial-image", "blast-tunnel"}) {
        const fs::path model = tmp.path / builder;
        std::vector<std::string> argv{kCli,      "model", builder, "--small",
                                      "--steps", "200",   "-o",    model.string()};
        if (std::string(builder) == "uniaxial-image") {
            argv.insert(argv.end(), {"--image", DLSM_EXAMPLES "/uniaxial-image/granite.pgm"});
        }
        INFO(builder);
        REQUIRE(dlsm::test::run(argv, tmp.path / (std::string(builder) + "-build")) == 0);
        CHECK(dlsm::test::run({kCli, "validate", model.string()}, tmp.path / "validate") == 0);
        const int rc = solve(2, model, tmp.path / (std::string(builder) + "-res"),
                             tmp.path / (std::string(builder) + "-run"));
        INFO(slurp(tmp.path / (std::string(builder) + "-run.err")));
        CHECK(rc == dlsm::kSolveCompleted);
        CHECK(dlsm::read_run_manifest(tmp.path / (std::string(builder) + "-res")).status ==
              dlsm::RunStatus::Completed);
    }
}

TEST_CASE("partner ids more than 2^31 apart give the bits of compact ids", "[cli][ids]") {
    // The partition reader keeps partner ids as 32-bit differences to the owner's id while they
    // fit and as the ids themselves otherwise: the same model renumbered id → 3·10⁹ id (order
    // kept) takes the second path and must end in the same state, on 1 and 2 ranks.
    TempDir tmp("ids");
    const fs::path model = make_bar(tmp.path, "bar", {{"frame_interval", 100}}, 200);
    dlsm::Model m = dlsm::load_model(model);
    const std::int64_t scale = 3'000'000'000;
    for (auto& id : m.data.particles.id)
        id *= scale;
    for (auto& pair : m.data.bonds.pairs)
        pair = {pair[0] * scale, pair[1] * scale};
    const fs::path far = tmp.path / "far";
    dlsm::save_model(far, m.config, m.data);
    for (int np : {1, 2}) {
        INFO(np << " ranks");
        const fs::path ra = tmp.path / ("r" + std::to_string(np)),
                       rb = tmp.path / ("rf" + std::to_string(np));
        REQUIRE(solve(np, model, ra, ra) == 0);
        REQUIRE(solve(np, far, rb, rb) == 0);
        const auto ma = dlsm::read_run_manifest(ra), mb = dlsm::read_run_manifest(rb);
        REQUIRE(ma.frames.size() == mb.frames.size());
        REQUIRE(ma.frames.size() >= 2);
        for (const auto& f : ma.frames) {
            auto gather = [&](const fs::path& dir, std::int64_t divide) {
                std::map<std::int64_t, std::tuple<dlsm::Vec3, dlsm::Vec3, dlsm::Sym6, float>> all;
                for (int r = 0; r < np; ++r) {
                    const auto fr = dlsm::read_frame_h5(dir / dlsm::frame_file_name(f.frame, r));
                    for (std::size_t i = 0; i < fr.size(); ++i) {
                        all[fr.id[i] / divide] = {fr.displacement[i], fr.velocity[i], fr.strain[i],
                                                  fr.damage[i]};
                    }
                }
                return all;
            };
            INFO("frame " << f.frame);
            const auto fa = gather(ra, 1), fb = gather(rb, scale);
            REQUIRE(fa.size() == m.data.particles.size());
            CHECK(fa == fb); // bit-exact
        }
        CHECK(slurp(ra / "history.csv") == slurp(rb / "history.csv"));
    }
}

TEST_CASE("bad input: a clear error naming the problem, exit status 2, nothing run",
          "[cli][bad-input]") {
    TempDir tmp("bad");
    const fs::path model = make_bar(tmp.path, "bar", nlohmann::json::object(), 50);
    SECTION("invalid model.json") {
        std::ifstream in(model / "model.json");
        nlohmann::json j = nlohmann::json::parse(in);
        j["materials"][0]["poisson_ratio"] = 0.3;
        std::ofstream(model / "model.json") << j.dump(2);
        CHECK(solve(1, model, tmp.path / "r", tmp.path / "r") == dlsm::kSolveBadInput);
        CHECK(slurp(tmp.path / "r.err").find("materials[0].poisson_ratio") != std::string::npos);
        CHECK(!fs::exists(tmp.path / "r" / "run.json"));
    }
    SECTION("a time step above the stable limit") {
        std::ifstream in(model / "model.json");
        nlohmann::json j = nlohmann::json::parse(in);
        j["solver"]["dt"] = 1e-5;
        std::ofstream(model / "model.json") << j.dump(2);
        CHECK(solve(1, model, tmp.path / "r", tmp.path / "r") == dlsm::kSolveBadInput);
        CHECK(slurp(tmp.path / "r.err").find("dt_crit") != std::string::npos);
    }
    SECTION("a results folder holding another run") {
        CHECK(solve(1, model, tmp.path / "r", tmp.path / "r1") == 0);
        const std::string before = slurp(tmp.path / "r" / "run.json");
        CHECK(solve(1, model, tmp.path / "r", tmp.path / "r2") == dlsm::kSolveBadInput);
        CHECK(slurp(tmp.path / "r2.err").find("--force") != std::string::npos);
        CHECK(slurp(tmp.path / "r" / "run.json") == before);
    }
    SECTION("a process grid that does not match the ranks") {
        CHECK(solve(2, model, tmp.path / "r", tmp.path / "r", {"--decomp", "3x1x1"}) ==
              dlsm::kSolveBadInput);
        CHECK(slurp(tmp.path / "r.err").find("3x1x1") != std::string::npos);
    }
}

namespace {

nlohmann::json read_json(const fs::path& file) {
    std::ifstream in(file);
    return nlohmann::json::parse(in);
}

void write_json(const fs::path& file, const nlohmann::json& j) {
    std::ofstream(file) << j.dump(2);
}

// `dlsm validate MODEL` and the daemon's `dlsmd validate-model MODEL`: both exit statuses, and
// the messages (dlsm's stderr; dlsmd's JSON line on stdout).
struct Validation {
    int dlsm = -1, dlsmd = -1;
    std::string dlsm_message, dlsmd_message;
};

Validation validate(const fs::path& model, const fs::path& log) {
    Validation v;
    v.dlsm = dlsm::test::run({kCli, "validate", model.string()}, log.string() + "-dlsm");
    v.dlsm_message = slurp(log.string() + "-dlsm.err");
    v.dlsmd = dlsm::test::run({DLSM_DLSMD_EXE, "validate-model", model.string()},
                              log.string() + "-dlsmd");
    const auto j = nlohmann::json::parse(slurp(log.string() + "-dlsmd.out"), nullptr, false);
    if (j.is_object())
        v.dlsmd_message = j.value("message", std::string());
    return v;
}

} // namespace

TEST_CASE("dlsm validate runs the solver's set-up checks; dlsm-solve never aborts",
          "[cli][validate]") {
    TempDir tmp("validate");
    const fs::path model = make_bar(tmp.path, "bar", nlohmann::json::object(), 50);
    {
        const Validation ok = validate(model, tmp.path / "ok");
        REQUIRE(ok.dlsm == 0);
        REQUIRE(ok.dlsmd == 0);
    }
    SECTION("particle volumes so small that the run takes 2^63 steps") {
        nlohmann::json j = read_json(model / "model.json");
        j["solver"].erase("steps");
        j["solver"]["duration"] = 1e-3;
        write_json(model / "model.json", j);
        dlsm::Model m = dlsm::load_model(model);
        for (double& v : m.data.particles.volume)
            v = 1e-52;
        dlsm::save_model(model, m.config, m.data);
        const Validation v = validate(model, tmp.path / "v");
        CHECK(v.dlsm == 2);
        CHECK(v.dlsmd == 2);
        for (const std::string& msg : {v.dlsm_message, v.dlsmd_message}) {
            INFO(msg);
            CHECK(msg.find("solver.duration: 0.001 s at dt = ") != std::string::npos);
            CHECK(msg.find("2^63 steps") != std::string::npos);
            CHECK(msg.find("/particles/volume") != std::string::npos);
        }
        const int rc = solve(1, model, tmp.path / "r", tmp.path / "r");
        CHECK(rc == dlsm::kSolveBadInput); // not 134 (an uncaught exception)
        const std::string err = slurp(tmp.path / "r.err");
        CHECK(err.find("dlsm-solve: error: solver.duration") != std::string::npos);
        CHECK(err.find("terminate called") == std::string::npos);
    }
    SECTION("a solver.dt 38 times the stable limit") {
        REQUIRE(dlsm::test::run({kCli, "validate", "--json", model.string()}, tmp.path / "json") ==
                0);
        const auto summary = nlohmann::json::parse(slurp(tmp.path / "json.out"));
        const double limit = summary.at("dt_critical_estimate").get<double>();
        nlohmann::json j = read_json(model / "model.json");
        j["solver"]["dt"] = 38 * limit;
        write_json(model / "model.json", j);
        const Validation v = validate(model, tmp.path / "v");
        CHECK(v.dlsm == 2);
        CHECK(v.dlsmd == 2);
        std::ostringstream dt;
        dt.precision(6);
        dt << 38 * limit;
        for (const std::string& msg : {v.dlsm_message, v.dlsmd_message}) {
            INFO(msg);
            CHECK(msg.find("solver.dt: " + dt.str() + " s is above the stable limit dt_crit = ") !=
                  std::string::npos);
            const auto at = msg.find("dt_crit = ");
            REQUIRE(at != std::string::npos);
            CHECK(std::stod(msg.substr(at + 10)) == Approx(limit).epsilon(1e-5));
        }
        CHECK(solve(1, model, tmp.path / "r", tmp.path / "r") == dlsm::kSolveBadInput);
    }
}

TEST_CASE("a run that diverges ends failed, naming the step and why, on any rank count",
          "[cli][diverged]") {
    TempDir tmp("diverged");
    const fs::path model = make_bar(tmp.path, "bar", {{"history_interval", 5}}, 40);
    // A start so fast that its kinetic energy overflows (valid: no bound on initial velocities).
    nlohmann::json j = read_json(model / "model.json");
    j["initial"] =
        nlohmann::json::array({{{"region", {{"shape", "all"}}}, {"velocity", {1e160, 0, 0}}}});
    write_json(model / "model.json", j);
    std::string message;
    for (int np : {1, 2}) {
        INFO(np << " ranks");
        const fs::path res = tmp.path / ("r" + std::to_string(np));
        const int rc = solve(np, model, res, res);
        // (mpirun passes a single rank's status on; with several it may report its own)
        if (np == 1)
            CHECK(rc == dlsm::kSolveDiverged);
        CHECK(rc != dlsm::kSolveCompleted);
        const auto m = dlsm::read_run_manifest(res);
        CHECK(m.status == dlsm::RunStatus::Failed);
        REQUIRE(m.message);
        CHECK(m.message->find("the run diverged at step 0") != std::string::npos);
        CHECK(m.message->find("kinetic_energy is ") != std::string::npos); // inf or nan
        CHECK(slurp(res.string() + ".err").find("diverged at step 0") != std::string::npos);
        if (np == 1)
            message = *m.message;
        CHECK(*m.message == message); // the same step and reason on every rank count
    }
}

// The box builder's default tension bar (issue 27, finding 5): on the random packing it used to
// diverge once bonds broke (nearly coplanar least-squares sets; docs/PHYSICS.md, "One step");
// on FCC-12 it broke no bond within its default run, though `dlsm model box --help` says it
// does. Both: completed, bonds broken before the end, the energy bounded.
TEST_CASE("the box builder's default bars break within their run and stay bounded",
          "[cli][default-bars]") {
    TempDir tmp("default-bars");
    // (FCC-12 at a quarter of the default cross-section and length: the same strains, 12x
    // fewer particles)
    for (const auto& [lattice, cells] :
         {std::pair<std::string, std::vector<std::string>>{"random", {}},
          {"fcc12", {"--cells", "6", "6", "24"}}}) {
        DYNAMIC_SECTION(lattice) {
            const fs::path model = tmp.path / lattice;
            std::vector<std::string> argv{kCli,    "model", "box",         "--lattice",
                                          lattice, "-o",    model.string()};
            argv.insert(argv.end(), cells.begin(), cells.end());
            REQUIRE(dlsm::test::run(argv, tmp.path / (lattice + "-build")) == 0);
            const fs::path res = tmp.path / (lattice + "-res");
            const int rc = solve(2, model, res, tmp.path / (lattice + "-run"));
            INFO(slurp(tmp.path / (lattice + "-run.err")));
            CHECK(rc == dlsm::kSolveCompleted);
            std::istringstream in(slurp(res / "history.csv"));
            std::string line;
            std::getline(in, line);
            const auto column = [&](const std::string& name) {
                std::istringstream h(line);
                std::string c;
                for (int k = 0; std::getline(h, c, ','); ++k) {
                    if (c == name)
                        return k;
                }
                FAIL("history.csv has no column " << name);
                return -1;
            };
            const int ke = column("kinetic_energy"), broken = column("broken_bonds");
            double max_ke = 0;
            std::int64_t rows = 0, first_break = -1, last_broken = 0;
            while (std::getline(in, line)) {
                std::vector<std::string> v;
                std::istringstream r(line);
                for (std::string c; std::getline(r, c, ',');)
                    v.push_back(c);
                REQUIRE(v.size() > std::size_t(std::max(ke, broken)));
                max_ke = std::max(max_ke, std::stod(v[std::size_t(ke)]));
                last_broken = std::stoll(v[std::size_t(broken)]);
                if (last_broken > 0 && first_break < 0)
                    first_break = rows;
                ++rows;
            }
            INFO("rows " << rows << ", first broken bond at row " << first_break
                         << ", max kinetic energy " << max_ke << " J");
            CHECK(last_broken > 0);
            CHECK(first_break > 0);
            CHECK(first_break < rows * 3 / 4); // breaks within the run, not at its very end
            CHECK(max_ke < 0.01);              // J: ~5e-4 at most; it diverged to 1e37
        }
    }
}

// Typos and help (issue 25): an unknown command or option is named with the nearest one, a
// command group without its command lists them, `dlsm help CMD` is CMD's --help; all exit 2
// (help: 0).
TEST_CASE("dlsm names a mistyped command or option and suggests the nearest", "[cli][typos]") {
    TempDir tmp("typos");
    const auto dlsm = [&](std::vector<std::string> args) {
        static int n = 0;
        args.insert(args.begin(), kCli);
        const fs::path log = tmp.path / ("c" + std::to_string(n++));
        const int rc = dlsm::test::run(args, log);
        return std::pair<int, std::string>{rc, slurp(log.string() + ".out") +
                                                   slurp(log.string() + ".err")};
    };
    const std::pair<std::vector<std::string>, std::string> cases[] = {
        {{"valdate", "bar"}, "'dlsm' has no command 'valdate' (did you mean 'validate'?)"},
        {{"model", "bx"}, "'dlsm model' has no command 'bx' (did you mean 'box'?)"},
        {{"model"}, "'dlsm model' needs a command: box, brazilian-disc,"},
        {{"model", "box", "--smal", "-o", (tmp.path / "m").string()},
         "'dlsm model box' has no option --smal (did you mean '--small'?)"},
        {{"status", "0123456789ab", "--servr", "tcp://127.0.0.1:1"},
         "'dlsm status' has no option --servr (did you mean '--server'?)"},
        {{"server", "sart"}, "'dlsm server' has no command 'sart' (did you mean 'start'?)"},
        {{"fetch", "0123456789ab", "--zzzzzz"}, "'dlsm fetch' has no option --zzzzzz; see"},
    };
    for (const auto& [args, expected] : cases) {
        const auto [rc, text] = dlsm(args);
        INFO(args.front() << ": " << text);
        CHECK(rc == 2);
        CHECK(text.find(expected) != std::string::npos);
    }
    const auto [rc, help] = dlsm({"help", "merge"});
    CHECK(rc == 0);
    CHECK(help.find("Usage: dlsm merge") != std::string::npos);
    CHECK(!fs::exists(tmp.path / "m"));
}

// Errors in the user's words (issue 25): a malformed job id before any connection, a model
// folder given to merge, an unknown option of dlsm-solve with its prefix; all exit 2.
TEST_CASE("bad arguments get errors in the user's words", "[cli][user-errors]") {
    TempDir tmp("user-errors");
    const fs::path model = make_bar(tmp.path, "bar", nlohmann::json::object(), 100);
    struct Case {
        std::vector<std::string> argv;
        std::string expected;
    };
    const Case cases[] = {
        {{kCli, "status", "nonexist", "--server", "tcp://127.0.0.1:1"},
         "no job 'nonexist' (job ids look like 3f9a1c2b7d4e"},
        {{kCli, "merge", model.string()}, "is a model folder (model.json), not a results folder"},
        {{kCli, "merge", tmp.path.string()}, "not a results folder (no run.json"},
        {{kSolve, "--bogus"}, "dlsm-solve: error: The following argument was not expected"},
    };
    int n = 0;
    for (const Case& c : cases) {
        const fs::path log = tmp.path / ("c" + std::to_string(n++));
        const int rc = dlsm::test::run(c.argv, log);
        const std::string err = slurp(log.string() + ".err");
        INFO(c.argv[1] << ": " << err);
        CHECK(rc == 2);
        CHECK(err.find(c.expected) != std::string::npos);
    }
}
