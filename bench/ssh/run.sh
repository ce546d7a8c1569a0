#!/usr/bin/env bash
# SSH tunnel benchmark (never part of the test run): result-transfer throughput of
# `dlsm fetch --server ssh://…` (ZeroMQ through the client's libssh tunnel, credit-based chunks,
# SHA-256 verified) against `scp` of the same files from the same sshd, in the same run, best
# of N each. A real OpenSSH sshd is started on a free loopback port with generated keys, and
# a dlsmd with CURVE on loopback behind it.
#   bench/ssh/run.sh [BUILD_DIR]        (default build/default; build dlsm, dlsmd, dlsm-solve first)
# Environment: DLSM_BENCH_CELLS ("40 40 80": 128,000 particles), DLSM_BENCH_FRAMES (20),
# DLSM_BENCH_RUNS (3). Needs root for sshd (as in CI). Prints the ratio last.
set -euo pipefail
cd "$(dirname "$0")/../.."
build=$(realpath "${1:-${DLSM_BUILD_DIR:-build/default}}")
dlsm=$build/client/dlsm
dlsmd=$build/server/dlsmd
for p in "$dlsm" "$dlsmd" "$build/solver/dlsm-solve" /usr/sbin/sshd /usr/bin/scp; do
  [[ -x $p ]] || { echo "bench: $p missing" >&2; exit 2; }
done
read -r -a cells <<<"${DLSM_BENCH_CELLS:-40 40 80}"
frames=${DLSM_BENCH_FRAMES:-20}
runs=${DLSM_BENCH_RUNS:-3}
if [[ $(id -u) -eq 0 ]]; then export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1; fi
export OMPI_MCA_mpi_yield_when_idle=1 OMP_WAIT_POLICY=passive
unset SSH_AUTH_SOCK

work=$(mktemp -d /tmp/dlsm-sshbench-XXXXXX)
sshd_pid=""; daemon_pid=""
cleanup() {
  for p in $daemon_pid $sshd_pid; do kill "$p" 2>/dev/null || true; wait "$p" 2>/dev/null || true; done
  rm -rf "$work"
}
trap cleanup EXIT
now_ms() { date +%s%3N; }
wait_for() { # wait_for SECONDS COMMAND...: poll a condition with a deadline
  local end=$(( $(date +%s) + $1 )); shift
  until "$@"; do (( $(date +%s) < end )) || return 1; sleep 0.05; done
}

echo "== sshd on a free loopback port"
mkdir -p /run/sshd "$work/ssh"
ssh-keygen -q -t ed25519 -N '' -f "$work/ssh/host_key"
ssh-keygen -q -t ed25519 -N '' -f "$work/ssh/user_key"
cp "$work/ssh/user_key.pub" "$work/ssh/authorized_keys"
for attempt in 1 2 3 4 5; do
  port=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
  cat >"$work/ssh/sshd_config" <<CFG
Port $port
ListenAddress 127.0.0.1
HostKey $work/ssh/host_key
AuthorizedKeysFile $work/ssh/authorized_keys
PidFile none
StrictModes no
UsePAM no
PermitRootLogin prohibit-password
PasswordAuthentication no
KbdInteractiveAuthentication no
AllowTcpForwarding yes
Subsystem sftp /usr/lib/openssh/sftp-server
SetEnv OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
CFG
  /usr/sbin/sshd -D -e -f "$work/ssh/sshd_config" 2>"$work/ssh/sshd.log" &
  sshd_pid=$!
  if wait_for 10 grep -q "Server listening on 127.0.0.1 port $port" "$work/ssh/sshd.log"; then break; fi
  kill "$sshd_pid" 2>/dev/null || true; sshd_pid=""
done
[[ -n $sshd_pid ]] || { echo "bench: sshd did not start: $(cat "$work/ssh/sshd.log")" >&2; exit 1; }
echo "[127.0.0.1]:$port $(cut -d' ' -f1,2 "$work/ssh/host_key.pub")" >"$work/known_hosts"
echo "   port $port"

echo "== dlsmd (CURVE) on tcp://127.0.0.1:*"
"$dlsmd" --foreground --state-dir "$work/state" --endpoint 'tcp://127.0.0.1:*' >"$work/dlsmd.out" 2>"$work/dlsmd.log" &
daemon_pid=$!
wait_for 30 test -s "$work/state/endpoint"
export DLSM_CONFIG_DIR=$work/config
"$dlsm" keys init >/dev/null 2>&1
server=(--server "ssh://root@127.0.0.1:$port$work/state" --known-hosts "$work/known_hosts"
        --ssh-key "$work/ssh/user_key" --remote-dlsmd "$dlsmd")

echo "== a job with large result files: box ${cells[*]} cells, $frames frames, 2 ranks"
"$dlsm" model box --cells "${cells[@]}" --steps $((2 * frames)) --frames "$frames" -o "$work/big" >/dev/null
job=$("$dlsm" submit "$work/big" --ranks 2 "${server[@]}" 2>/dev/null)
"$dlsm" watch "$job" "${server[@]}" >/dev/null
results=$work/state/jobs/$job/results
mapfile -t files < <(cd "$results" && find frames -name '*.h5' -type f | sort; ls run.json history.csv progress.jsonl)
bytes=0
for f in "${files[@]}"; do bytes=$((bytes + $(stat -c %s "$results/$f"))); done
(cd "$results" && cat "${files[@]}" >/dev/null) # both read from the page cache
echo "   ${#files[@]} files, $bytes bytes"

scp_opts=(-q -P "$port" -i "$work/ssh/user_key" -o "UserKnownHostsFile=$work/known_hosts"
          -o StrictHostKeyChecking=yes -o BatchMode=yes)
best_tunnel=999999999; best_scp=999999999
for i in $(seq "$runs"); do
  rm -rf "$work/out" "$work/scp"
  t0=$(now_ms)
  "$dlsm" fetch "$job" -o "$work/out" "${server[@]}" >/dev/null 2>"$work/fetch.err"
  t1=$(now_ms)
  mkdir -p "$work/scp"
  scp "${scp_opts[@]}" -r "root@127.0.0.1:$results/frames" "root@127.0.0.1:$results/run.json" \
      "root@127.0.0.1:$results/history.csv" "root@127.0.0.1:$results/progress.jsonl" "$work/scp/"
  t2=$(now_ms)
  (( t1 - t0 < best_tunnel )) && best_tunnel=$((t1 - t0))
  (( t2 - t1 < best_scp )) && best_scp=$((t2 - t1))
  echo "   run $i: dlsm fetch over ssh $((t1 - t0)) ms, scp $((t2 - t1)) ms"
done
cmp -s "$work/out/${files[0]}" "$results/${files[0]}" || { echo "bench: fetched file differs" >&2; exit 1; }
python3 - "$bytes" "$best_tunnel" "$best_scp" <<'PY'
import sys
b, t, s = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
mb = b / 1e6
print(f"dlsm fetch through the SSH tunnel: {mb / (t / 1000):.1f} MB/s ({t} ms for {mb:.1f} MB, best of runs)")
print(f"scp from the same sshd:            {mb / (s / 1000):.1f} MB/s ({s} ms)")
print(f"ratio tunnel/scp: {s / t:.2f}")
PY
