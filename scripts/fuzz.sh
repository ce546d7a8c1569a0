#!/usr/bin/env bash
# Builds the libFuzzer targets (cmake preset "fuzz": clang++, ASan + UBSan) and runs each for a
# while; exits non-zero if any target finds a crash, a sanitizer report, a leak, a timeout or an
# out-of-memory input (docs/FUZZING.md).
#
#   scripts/fuzz.sh [--seconds N] [--regress] [--no-build] [--jobs J] [TARGET...]
#
#   --seconds N   fuzzing time per target (default 60, or $DLSM_FUZZ_SECONDS)
#   --regress     no fuzzing: run every target once over its committed seeds and regression
#                 inputs (tests/fuzz/corpus/<target>, tests/fuzz/regressions/<target>); seconds
#   --no-build    use the binaries already in build/fuzz
#   --jobs J      build parallelism (default 2)
#   TARGET        protocol header manifest config_json model_json particles_h5 (default: all)
#
# Where things land (under build/fuzz, never committed):
#   fuzz-corpus/<target>/     inputs the fuzzer found interesting (kept between runs: a longer
#                             campaign continues from there)
#   fuzz-artifacts/<target>/  crash-*, leak-*, timeout-*, oom-* reproducers of findings
#   fuzz-logs/<target>.log    the fuzzer's output
set -euo pipefail

here=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
seconds=${DLSM_FUZZ_SECONDS:-60}
regress=0
build=1
jobs=2
all=(protocol header manifest config_json model_json particles_h5)
targets=()

usage() {
    sed -n '2,20p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//' >&2
    exit 2
}
while [[ $# -gt 0 ]]; do
    case $1 in
    --seconds)
        [[ $# -ge 2 && $2 =~ ^[0-9]+$ && $2 -ge 1 ]] || { echo "$0: --seconds needs a whole number >= 1" >&2; exit 2; }
        seconds=$2
        shift 2
        ;;
    --regress) regress=1; shift ;;
    --no-build) build=0; shift ;;
    --jobs)
        [[ $# -ge 2 && $2 =~ ^[0-9]+$ && $2 -ge 1 ]] || { echo "$0: --jobs needs a whole number >= 1" >&2; exit 2; }
        jobs=$2
        shift 2
        ;;
    -h | --help) usage ;;
    -*) echo "$0: unknown option $1" >&2; usage ;;
    *)
        known=0
        for t in "${all[@]}"; do [[ $1 == "$t" ]] && known=1; done
        [[ $known == 1 ]] || { echo "$0: unknown target '$1' (one of: ${all[*]})" >&2; exit 2; }
        targets+=("$1")
        shift
        ;;
    esac
done
[[ ${#targets[@]} -gt 0 ]] || targets=("${all[@]}")
[[ $seconds =~ ^[0-9]+$ ]] || { echo "$0: DLSM_FUZZ_SECONDS must be a whole number" >&2; exit 2; }

build_dir=$here/build/fuzz
if [[ $build == 1 ]]; then
    (cd "$here" && cmake --preset fuzz >/dev/null)
    cmake --build "$build_dir" -j "$jobs" --target $(printf 'fuzz_%s ' "${targets[@]}")
fi

# Per-target options: the longest input worth trying (a header is at most 64 KiB; model.json
# seeds are a few KiB; the particles.h5 seed sets its own bound).
max_len() {
    case $1 in
    protocol) echo 80000 ;;
    header | manifest) echo 66000 ;;
    config_json | model_json) echo 16384 ;;
    *) echo 0 ;;
    esac
}
dict() {
    case $1 in
    protocol) echo "$here/tests/fuzz/protocol.dict" ;;
    header | manifest) echo "$here/tests/fuzz/header.dict" ;;
    esac
}

export ASAN_OPTIONS=${ASAN_OPTIONS:-abort_on_error=1:detect_leaks=1}
export LSAN_OPTIONS=${LSAN_OPTIONS:-suppressions=$here/tests/fuzz/lsan.supp:print_suppressions=0}
export UBSAN_OPTIONS=${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}
failed=()
for t in "${targets[@]}"; do
    bin=$build_dir/tests/fuzz/fuzz_$t
    [[ -x $bin ]] || { echo "$0: $bin is missing (build without --no-build)" >&2; exit 1; }
    seeds=$here/tests/fuzz/corpus/$t
    regressions=$here/tests/fuzz/regressions/$t
    mkdir -p "$build_dir/fuzz-logs"
    log=$build_dir/fuzz-logs/$t.log
    if [[ $regress == 1 ]]; then
        inputs=("$seeds"/*)
        [[ -d $regressions ]] && inputs+=("$regressions"/*)
        echo "== fuzz_$t: ${#inputs[@]} seed and regression inputs"
        if ! "$bin" -runs=0 "${inputs[@]}" >"$log" 2>&1; then
            failed+=("$t")
            tail -n 40 "$log"
        fi
        continue
    fi
    corpus=$build_dir/fuzz-corpus/$t
    artifacts=$build_dir/fuzz-artifacts/$t
    mkdir -p "$corpus" "$artifacts"
    # -len_control=20: the length limit grows 5x faster than by default, so that a 30-60 s run
    # reaches the inputs of several KiB where unbounded quoting shows.
    opts=(-max_total_time="$seconds" -timeout=10 -rss_limit_mb=2048 -print_final_stats=1 -len_control=20
          -artifact_prefix="$artifacts/" -max_len="$(max_len "$t")")
    d=$(dict "$t")
    [[ -n $d ]] && opts+=(-dict="$d")
    # libhdf5 1.10.8 itself can loop on a damaged file (docs/FUZZING.md, "Findings"): not ours
    # to fix, and contained in the daemon by the validator's deadline. The particles.h5 target
    # runs its inputs in a child (fork mode) whose timeouts are recorded in the artifacts but
    # not counted as findings; crashes, sanitizer reports, leaks and out-of-memory still are.
    [[ $t == particles_h5 ]] && opts+=(-fork=1 -ignore_timeouts=1 -ignore_ooms=0 -ignore_crashes=0)
    dirs=("$corpus" "$seeds")
    [[ -d $regressions ]] && dirs+=("$regressions")
    echo "== fuzz_$t: $seconds s (log $log)"
    if "$bin" "${opts[@]}" "${dirs[@]}" >"$log" 2>&1; then
        runs=$(grep -Eo 'stat::number_of_executed_units: *[0-9]+' "$log" | grep -Eo '[0-9]+$' || echo '?')
        echo "fuzz_$t: no findings in $runs runs"
    else
        failed+=("$t")
        echo "fuzz_$t: FINDING (reproducer in $artifacts):"
        grep -E 'ERROR: |FUZZ_CHECK|runtime error|SUMMARY|Test unit written' "$log" | head -n 20 || tail -n 40 "$log"
    fi
done

if [[ ${#failed[@]} -gt 0 ]]; then
    echo "$0: findings in: ${failed[*]}" >&2
    exit 1
fi
echo "$0: no findings (${targets[*]})"
