#!/usr/bin/env bash
# Daemon transfer benchmark (never part of the test run):
#   1. result-transfer throughput: `dlsm fetch` of a finished job's result files from a dlsmd on
#      loopback TCP, against a raw TCP copy of the same bytes (bench/transfer/raw_copy.cpp: one
#      connection, read → write, no protocol, no hashing) in the same run, best of 3 each;
#   2. submit-to-running latency on an idle daemon: from the start of `dlsm submit` to the job's
#      `running` event (the shepherd has started mpirun), with its parts, next to the time
#      `mpirun -np 2 /bin/true` takes (the mpirun start the target excludes).
# Prints the throughput ratio last (target >= 0.8).
#   bench/transfer/run.sh [BUILD_DIR]          (default build/default; configure + build first)
# Environment: DLSM_BENCH_CELLS ("40 40 80": 128,000 particles), DLSM_BENCH_FRAMES (60),
# DLSM_BENCH_RUNS (3), DLSM_BENCH_JOBS (5 latency jobs).
set -euo pipefail
cd "$(dirname "$0")/../.."
build=$(realpath "${1:-${DLSM_BUILD_DIR:-build/default}}")
dlsm=$build/client/dlsm
dlsmd=$build/server/dlsmd
for p in "$dlsm" "$dlsmd" "$build/solver/dlsm-solve"; do
  [[ -x $p ]] || { echo "bench: $p missing: build first (cmake --build $build)" >&2; exit 2; }
done
read -r -a cells <<<"${DLSM_BENCH_CELLS:-40 40 80}"
frames=${DLSM_BENCH_FRAMES:-60}
runs=${DLSM_BENCH_RUNS:-3}
jobs=${DLSM_BENCH_JOBS:-5}
if [[ $(id -u) -eq 0 ]]; then export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1; fi
export OMPI_MCA_mpi_yield_when_idle=1 OMP_WAIT_POLICY=passive

work=$(mktemp -d /tmp/dlsm-bench-XXXXXX)
daemon_pid=""
cleanup() {
  if [[ -n $daemon_pid ]]; then kill "$daemon_pid" 2>/dev/null || true; wait "$daemon_pid" 2>/dev/null || true; fi
  rm -rf "$work"
}
trap cleanup EXIT
now_ms() { date +%s%3N; }
# CPU time (user + system, ms) a process has used so far, children waited for included.
cpu_ms() { awk -v hz="$(getconf CLK_TCK)" '{print int(($14 + $15 + $16 + $17) * 1000 / hz)}' "/proc/$1/stat"; }

echo "== building the raw TCP baseline"
g++ -O2 -std=c++17 bench/transfer/raw_copy.cpp -o "$work/raw_copy"

echo "== starting dlsmd on tcp://127.0.0.1:*"
"$dlsmd" --foreground --state-dir "$work/state" --endpoint 'tcp://127.0.0.1:*' --allow-plaintext >"$work/dlsmd.out" 2>"$work/dlsmd.log" &
daemon_pid=$!
for _ in $(seq 200); do [[ -s $work/state/endpoint ]] && break; sleep 0.05; done
ep=$(cat "$work/state/endpoint")
echo "   $ep"

echo "== a job with large result files: box ${cells[*]} cells, $frames frames, 2 ranks"
"$dlsm" model box --cells "${cells[@]}" --steps $((2 * frames)) --frames "$frames" -o "$work/big" >/dev/null
job=$("$dlsm" submit "$work/big" --ranks 2 --server "$ep" 2>/dev/null)
"$dlsm" watch "$job" --server "$ep" >/dev/null
results=$work/state/jobs/$job/results
mapfile -t files < <(cd "$results" && find frames -name '*.h5' -type f | sort; ls run.json history.csv progress.jsonl)
bytes=0
for f in "${files[@]}"; do bytes=$((bytes + $(stat -c %s "$results/$f"))); done
(cd "$results" && cat "${files[@]}" >/dev/null) # both sides read from the page cache
echo "   ${#files[@]} files, $bytes bytes"

best_dlsm=999999999; best_raw=999999999; cpu_dlsm=""; cpu_raw=""
for i in $(seq "$runs"); do
  rm -rf "$work/out"
  # Each side's CPU time: the client (and the raw fetcher) in a subshell that waits for it, the
  # daemon from its /proc counters.
  d0=$(cpu_ms "$daemon_pid")
  t0=$(now_ms)
  c=$(bash -c '"$@" >/dev/null 2>&1 || exit 1; awk -v hz="$(getconf CLK_TCK)" "{print int((\$16 + \$17) * 1000 / hz)}" /proc/$$/stat' _ \
        "$dlsm" fetch "$job" -o "$work/out" --server "$ep")
  t1=$(now_ms)
  d_ms=$((t1 - t0)); d_cpu="client $c + daemon $(($(cpu_ms "$daemon_pid") - d0))"
  ((d_ms < best_dlsm)) && { best_dlsm=$d_ms; cpu_dlsm=$d_cpu; }
  rm -rf "$work/raw" "$work/port"; mkdir "$work/raw"
  (cd "$results" && "$work/raw_copy" serve "$work/port" "${files[@]}" || exit 1; cpu_ms $BASHPID >"$work/serve_cpu") &
  serve=$!
  for _ in $(seq 200); do [[ -s $work/port ]] && break; sleep 0.01; done
  t0=$(now_ms)
  out=$(bash -c '"$@" || exit 1; awk -v hz="$(getconf CLK_TCK)" "{print int((\$16 + \$17) * 1000 / hz)}" /proc/$$/stat' _ \
          "$work/raw_copy" fetch "$(cat "$work/port")" "$work/raw")
  t1=$(now_ms)
  wait "$serve"
  got=${out%%$'\n'*}
  [[ $got -eq $bytes ]] || { echo "bench: raw copy moved $got of $bytes bytes" >&2; exit 1; }
  r_ms=$((t1 - t0)); r_cpu="fetch ${out##*$'\n'} + serve $(cat "$work/serve_cpu")"
  ((r_ms < best_raw)) && { best_raw=$r_ms; cpu_raw=$r_cpu; }
  echo "   run $i: dlsm fetch $d_ms ms (CPU ms: $d_cpu), raw TCP $r_ms ms (CPU ms: $r_cpu)"
done
# dlsm fetch's time includes starting the client, connecting, the manifest, hashing every byte
# (SHA-256, verified), the .part files and renames. With as many busy threads as cores, the CPU
# time of both sides over the number of cores bounds the wall time from below.
mb() { python3 -c "print(f'{$1 / 1e6 / ($2 / 1e3):.0f}')"; }
echo "   dlsm fetch: best ${best_dlsm} ms  ($(mb "$bytes" "$best_dlsm") MB/s; CPU ms: $cpu_dlsm; $(nproc) cores)"
echo "   raw TCP:    best ${best_raw} ms  ($(mb "$bytes" "$best_raw") MB/s; CPU ms: $cpu_raw)"

echo "== submit-to-running latency on an idle daemon ($jobs jobs, 432 particles)"
"$dlsm" model box --cells 6 6 12 --steps 200 --frames 1 -o "$work/tiny" >/dev/null
lat=()
for i in $(seq "$jobs"); do
  t0=$(now_ms)
  j=$("$dlsm" submit "$work/tiny" --ranks 2 --server "$ep" 2>/dev/null)
  "$dlsm" watch "$j" --server "$ep" >/dev/null
  lat+=("$(python3 - "$work/state/jobs/$j/events.jsonl" "$t0" <<'EOF'
import json, sys, datetime
t0 = int(sys.argv[2])
ms = lambda s: int(datetime.datetime.strptime(s, "%Y-%m-%dT%H:%M:%S.%fZ").replace(tzinfo=datetime.timezone.utc).timestamp() * 1000)
at = {}
for line in open(sys.argv[1]):
    e = json.loads(line)
    if e.get("type") == "state" and e["state"] not in at:
        at[e["state"]] = ms(e["time"])
print(at["running"] - t0, at["queued"] - at["uploading"], at["starting"] - at["queued"],
      at["running"] - at["starting"], at["uploading"] - t0)
EOF
)")
done
t0=$(now_ms); mpirun -np 2 --oversubscribe /bin/true; t1=$(now_ms)
mpirun_ms=$((t1 - t0))
python3 - "$mpirun_ms" "${lat[@]}" <<'EOF'
import sys, statistics
mpirun = int(sys.argv[1])
rows = [list(map(int, r.split())) for r in sys.argv[2:]]
col = lambda k: statistics.median(r[k] for r in rows)
print(f"   submit -> running: median {col(0):.0f} ms (min {min(r[0] for r in rows)}, max {max(r[0] for r in rows)})")
print(f"     client start + connect + submit -> job on disk: {col(4):.0f} ms")
print(f"     upload + verify + validate (uploading -> queued): {col(1):.0f} ms")
print(f"     queue (queued -> starting): {col(2):.0f} ms")
print(f"     shepherd + fork of mpirun (starting -> running): {col(3):.0f} ms")
print(f"   mpirun -np 2 /bin/true: {mpirun} ms (the mpirun start, not included above)")
EOF
python3 -c "print(f'transfer ratio (dlsm fetch / raw TCP, same bytes): {$best_raw / $best_dlsm:.2f}')"
