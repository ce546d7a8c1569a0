#!/usr/bin/env bash
# Solver throughput and memory benchmark (never part of the test run), DLSM next to LAMMPS on
# the identical simple-cubic 18-neighbour block (6 face + 12 edge-diagonal bonds, spacing 1 mm,
# free surfaces), measured side by side in one run:
#   - dlsm-solve: full DLSM (nu = 0.2: normal + shear springs, energy shear form) and normal
#     springs only (nu = 0.25: k_s = 0), at 1 rank x 1 thread, 1 rank x 2 threads, 2 ranks x 1
#     thread; the model is `dlsm model box --cells n n n --load none`.
#   - LAMMPS (Debian `lmp`): the same lattice written by bench/solver/lammps_lattice.cpp,
#     bond_style harmonic (k/2, r0 = a, a*sqrt2), no pair style, fix nve, at 1 and 2 ranks.
# Throughput = particles x steps / wall time of the step loop only (dlsm-solve: the "step loop"
# time of its completion log line, Simulation::step without frames, history, progress or
# checkpoints; LAMMPS: its "Loop time"). Memory = max RSS (/usr/bin/time -v) summed over ranks
# divided by N. Set-up and I/O are reported separately (total wall of the command).
# The machine's 2 cores are shared: only ratios measured in the same run mean anything.
#   bench/solver/run.sh [BUILD_DIR]     (default build/bench; configured and built if missing)
# Environment: DLSM_BENCH_CELLS ("50 100": N = 125,000 and 1,000,000), DLSM_BENCH_STEPS
# (particle-steps per run, 2.5e7: 200 steps at 125k, 25 at 1M), DLSM_BENCH_LAMMPS (1: run it),
# DLSM_BENCH_BASELINE (path of another dlsm-solve, e.g. a build of the previous commit: each
# dlsm run is repeated with it, rows "dlsm-base", and the before/after ratios are printed),
# DLSM_BENCH_BASELINE_CELLS (the sizes the baseline runs at; default all), DLSM_BENCH_REPEATS
# (rounds, default 3: every configuration of a size, LAMMPS included, runs once per round, the
# rounds one after the other, and each row reports the median round; this machine's speed drifts
# by tens of percent within minutes, so only configurations measured in the same rounds are
# compared). DLSM_SIMD (avx512, avx2, base, none) is passed to dlsm-solve: which structured
# vector kernels it runs (default: the best this CPU has; each run's line names them).
# DLSM_BENCH_PIN (1: default): every one-core configuration (dlsm 1x1, LAMMPS 1 rank) runs once
# per CPU per round, pinned with taskset (rows "1x1@cpuK"): this kind of machine's two vCPUs
# differ by up to 40 % at the same moment, so a one-core run on whichever CPU the kernel chose
# made the per-core ratios and the efficiencies a coin toss. Per-core ratios are then given per
# CPU, and a parallel efficiency is the two-core rate over the sum of the one-core rates of the
# CPUs (what perfect use of both would reach), not over twice one of them.
set -euo pipefail
cd "$(dirname "$0")/../.."
root=$PWD
build=$(realpath -m "${1:-${DLSM_BUILD_DIR:-build/bench}}")
read -r -a sizes <<<"${DLSM_BENCH_CELLS:-50 100}"
budget=${DLSM_BENCH_STEPS:-25000000}
run_lammps=${DLSM_BENCH_LAMMPS:-1}
repeats=${DLSM_BENCH_REPEATS:-3}
baseline=${DLSM_BENCH_BASELINE:-}
read -r -a baseline_cells <<<"${DLSM_BENCH_BASELINE_CELLS:-${sizes[*]}}"
if [[ $(id -u) -eq 0 ]]; then export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1; fi
export OMP_PROC_BIND=false OMP_WAIT_POLICY=active
mpirun_=(mpirun --oversubscribe --bind-to none -x OMP_NUM_THREADS=1)
pin=${DLSM_BENCH_PIN:-1}
command -v taskset >/dev/null || pin=0
(( $(nproc) >= 2 )) || pin=0
# the CPUs one-core configurations run on ("-": unpinned): the two that the two-core runs use
# (the efficiencies compare two-core rates with the sum of these CPUs' one-core rates)
cpus=(-)
[[ $pin == 1 ]] && cpus=(0 1)
# pinned CPU: the command prefix (one_core_) and layout suffix (at_) of a one-core run on CPU $1
one_core() {
  one_core_=() at_=""
  if [[ $1 != - ]]; then one_core_=(taskset -c "$1") at_="@cpu$1"; fi
}

echo "== building (${build})"
if [[ ! -x $build/solver/dlsm-solve || ! -x $build/client/dlsm ]]; then
  if [[ $build == "$root/build/bench" ]]; then
    cmake --preset bench >/dev/null
  else
    cmake -S . -B "$build" -DCMAKE_BUILD_TYPE=Release -DDLSM_NATIVE=ON -DDLSM_BUILD_TESTS=OFF >/dev/null
  fi
fi
# The solver is always brought up to date; the model builder (whose code does not affect the
# timings) only when missing or with DLSM_BENCH_BUILD_CLIENT=1.
targets=(dlsm-solve)
[[ -x $build/client/dlsm && ${DLSM_BENCH_BUILD_CLIENT:-0} != 1 ]] || targets+=(dlsm)
cmake --build "$build" -j2 --target "${targets[@]}" >/dev/null
dlsm=$build/client/dlsm
solve=$build/solver/dlsm-solve
if [[ $run_lammps == 1 ]] && ! command -v lmp >/dev/null; then
  echo "== installing Debian lammps"
  apt-get install -y lammps >/dev/null
fi

work=$(mktemp -d /tmp/dlsm-solver-bench-XXXXXX)
trap 'rm -rf "$work"' EXIT
g++ -O2 -std=c++17 bench/solver/lammps_lattice.cpp -o "$work/lammps_lattice"

# rss_sum FILE... : sum of "Maximum resident set size" (kB) over /usr/bin/time -v reports.
rss_sum() { awk '/Maximum resident set size/ {s += $NF} END {print s + 0}' "$@"; }
rows=() # code|mode|N|layout|steps|loop_s|psteps|bonds|bytes_per_particle|total_s

# dlsm_run MODEL N STEPS RANKS THREADS MODE CPU [SOLVER CODE]   (CPU: a one-core run's, or -)
dlsm_run() {
  local model=$1 n=$2 steps=$3 ranks=$4 threads=$5 mode=$6 cpu=$7 solve=${8:-$solve} code=${9:-dlsm}
  local tag out log t0 t1
  one_core "$cpu"
  tag=$code-$(basename "$model")-${ranks}r${threads}t${at_}-$round
  out=$work/out-$tag
  log=$work/$tag.log
  t0=$(date +%s.%N)
  if [[ $ranks == 1 ]]; then
    OMP_NUM_THREADS=$threads "${one_core_[@]}" /usr/bin/time -v -o "$work/$tag.time.0" \
      "$solve" "$model" -o "$out" --threads "$threads" -q 2>"$log"
  else
    "${mpirun_[@]}" -np "$ranks" sh -c '/usr/bin/time -v -o "$0.$OMPI_COMM_WORLD_RANK" "$@"' \
      "$work/$tag.time" "$solve" "$model" -o "$out" --threads "$threads" -q 2>"$log"
  fi
  t1=$(date +%s.%N)
  local loop bonds rss
  loop=$(sed -n 's/.*step loop \([0-9.e+-]*\) s.*/\1/p' "$log" | tail -1)
  bonds=$(sed -n 's/.*particles, \([0-9]*\) bonds.*/\1/p' "$log" | tail -1)
  [[ -n $loop && -n $bonds ]] || { echo "bench: dlsm-solve failed ($tag):" >&2; cat "$log" >&2; exit 1; }
  rss=$(rss_sum "$work/$tag".time.*)
  rows+=("$code|$mode|$n|${ranks}x${threads}${at_}|$steps|$loop|$(echo "$n*$steps/$loop" | bc -l)|$bonds|$(echo "$rss*1024/$n" | bc -l)|$(echo "$t1-$t0" | bc -l)")
  local simd
  simd=$(sed -n 's/.* threads each, \([a-z0-9]*\) vector kernels.*/\1/p' "$log" | head -1)
  printf '   %-24s %6d steps  step loop %8.3f s  %.3g particle-steps/s  %4.0f B/particle  (%s kernels)\n' \
    "$tag" "$steps" "$loop" "$(echo "$n*$steps/$loop" | bc -l)" "$(echo "$rss*1024/$n" | bc -l)" "${simd:-?}"
  rm -rf "$out" "$work/$tag".time.*
}

# lammps_run DATA N STEPS RANKS CPU
lammps_run() {
  local data=$1 n=$2 steps=$3 ranks=$4 cpu=$5 tag in log t0 t1
  one_core "$cpu"
  tag=lammps-$n-${ranks}r${at_}-$round
  in=$work/$tag.in
  log=$work/$tag.log
  # SI units; k_n of the nu = 0.25 DLSM run: E a / (5 (1 - 2 nu)), E = 36 GPa, a = 1 mm;
  # LAMMPS harmonic E = K (r - r0)^2, so K = k_n / 2. dt = 0.3 x sqrt(m / (3 k_n)).
  cat >"$in" <<EOF
units si
atom_style bond
boundary f f f
atom_modify map array
special_bonds lj/coul 0 1 1
read_data $data
bond_style harmonic
bond_coeff 1 7.2e6 1.0e-3
bond_coeff 2 7.2e6 1.41421356237e-3
pair_style none
comm_modify cutoff 2.0e-3
neighbor 1.0e-4 bin
neigh_modify delay 0 every 1 check yes
velocity all create 3.0e14 4928459 dist gaussian
fix 1 all nve
timestep 5.0e-8
thermo 0
run $steps
EOF
  t0=$(date +%s.%N)
  if [[ $ranks == 1 ]]; then
    "${one_core_[@]}" /usr/bin/time -v -o "$work/$tag.time.0" lmp -in "$in" -log none -screen "$log" >/dev/null
  else
    "${mpirun_[@]}" -np "$ranks" sh -c '/usr/bin/time -v -o "$0.$OMPI_COMM_WORLD_RANK" "$@"' \
      "$work/$tag.time" lmp -in "$in" -log none -screen "$log" >/dev/null
  fi
  t1=$(date +%s.%N)
  local loop bonds rss
  loop=$(sed -n 's/^Loop time of \([0-9.e+-]*\) on.*/\1/p' "$log" | tail -1)
  bonds=$(sed -n 's/^ *\([0-9]*\) bonds$/\1/p' "$log" | head -1)
  [[ -n $loop ]] || { echo "bench: lmp failed ($tag):" >&2; cat "$log" >&2; exit 1; }
  rss=$(rss_sum "$work/$tag".time.*)
  rows+=("lammps|harmonic|$n|${ranks}x1${at_}|$steps|$loop|$(echo "$n*$steps/$loop" | bc -l)|${bonds:-0}|$(echo "$rss*1024/$n" | bc -l)|$(echo "$t1-$t0" | bc -l)")
  printf '   %-24s %6d steps  loop time %8.3f s  %.3g particle-steps/s  %4.0f B/particle\n' \
    "$tag" "$steps" "$loop" "$(echo "$n*$steps/$loop" | bc -l)" "$(echo "$rss*1024/$n" | bc -l)"
  rm -f "$work/$tag".time.*
}

for c in "${sizes[@]}"; do
  n=$((c * c * c))
  steps=$(( budget / n )); (( steps >= 10 )) || steps=10
  echo "== N = $n ($c x $c x $c), $steps steps, $repeats rounds"
  for mode in full normal; do
    nu=0.2; [[ $mode == normal ]] && nu=0.25
    m=$work/$mode-$c
    "$dlsm" model box --cells "$c" "$c" "$c" --load none --poisson-ratio "$nu" --steps "$steps" \
      --frames 0 -o "$m" >/dev/null
    # History and progress at the first and last step only (as LAMMPS's `thermo 0`): a short
    # benchmark run would otherwise record a history row every step (the builder's default is
    # every steps/2000).
    sed -i -E 's/"(history|progress)_interval": [0-9]+/"\1_interval": '"$steps"'/' "$m/model.json"
    # The cuts are a separate step (`dlsm-solve cut`): neither in the timed loop nor in the
    # runs' peak memory (a run without a partition for its rank count cuts one in-process).
    "$solve" cut "$m" --ranks 1 >/dev/null
    "$solve" cut "$m" --ranks 2 >/dev/null
  done
  [[ $run_lammps == 1 ]] && "$work/lammps_lattice" "$c" "$c" "$c" 1.0e-3 "$work/lattice-$c.data"
  for round in $(seq "$repeats"); do
    echo "   -- round $round"
    for mode in full normal; do
      layouts=()
      for cpu in "${cpus[@]}"; do layouts+=("1 1 $cpu"); done
      layouts+=("1 2 -" "2 1 -")
      for layout in "${layouts[@]}"; do
        read -r r t cpu <<<"$layout"
        dlsm_run "$work/$mode-$c" "$n" "$steps" "$r" "$t" "$mode" "$cpu"
        [[ -n $baseline && " ${baseline_cells[*]} " == *" $c "* ]] &&
          dlsm_run "$work/$mode-$c" "$n" "$steps" "$r" "$t" "$mode" "$cpu" "$baseline" dlsm-base
      done
    done
    if [[ $run_lammps == 1 ]]; then
      for cpu in "${cpus[@]}"; do lammps_run "$work/lattice-$c.data" "$n" "$steps" 1 "$cpu"; done
      lammps_run "$work/lattice-$c.data" "$n" "$steps" 2 -
    fi
  done
  rm -rf "$work/full-$c" "$work/normal-$c" "$work/lattice-$c.data"
done

# ---- the rounds of each configuration: the median step loop (and its spread), the largest
# memory, the median command wall
median() { printf '%s\n' "$@" | sort -g | awk '{v[NR] = $1} END {print (NR % 2) ? v[(NR + 1) / 2] : (v[NR / 2] + v[NR / 2 + 1]) / 2}'; }
raw=("${rows[@]}")
rows=()
declare -A seen=()
for r in "${raw[@]}"; do
  IFS='|' read -r -a f <<<"$r"
  key="${f[0]}|${f[1]}|${f[2]}|${f[3]}"
  [[ -n ${seen[$key]:-} ]] && continue
  seen[$key]=1
  loops=() bpps=() tots=()
  for q in "${raw[@]}"; do
    IFS='|' read -r -a g <<<"$q"
    [[ "${g[0]}|${g[1]}|${g[2]}|${g[3]}" == "$key" ]] || continue
    loops+=("${g[5]}") bpps+=("${g[8]}") tots+=("${g[9]}")
  done
  loop=$(median "${loops[@]}")
  lo=$(printf '%s\n' "${loops[@]}" | sort -g | head -1)
  hi=$(printf '%s\n' "${loops[@]}" | sort -g | tail -1)
  bpp=$(printf '%s\n' "${bpps[@]}" | sort -g | tail -1)
  rows+=("${f[0]}|${f[1]}|${f[2]}|${f[3]}|${f[4]}|$loop|$(echo "${f[2]}*${f[4]}/$loop" | bc -l)|${f[7]}|$bpp|$(median "${tots[@]}")|$lo|$hi")
done

# ---- table and ratios
get() { # get CODE MODE N LAYOUT FIELD(1-based in the row)
  local r
  for r in "${rows[@]}"; do
    IFS='|' read -r -a f <<<"$r"
    if [[ ${f[0]} == "$1" && ${f[1]} == "$2" && ${f[2]} == "$3" && ${f[3]} == "$4" ]]; then
      echo "${f[$5]}"; return
    fi
  done
  echo ""
}
echo
echo "| code | mode | N | ranks x threads | steps | step loop (s), median | rounds' range (s) | particle-steps/s | bond evaluations/s | bytes/particle | command wall (s) |"
echo "|---|---|---|---|---|---|---|---|---|---|---|"
for r in "${rows[@]}"; do
  IFS='|' read -r code mode n lay steps loop ps bonds bpp tot lo hi <<<"$r"
  printf '| %s | %s | %s | %s | %s | %.3f | %.3f–%.3f | %.3g | %.3g | %.0f | %.1f |\n' "$code" "$mode" "$n" "$lay" \
    "$steps" "$loop" "$lo" "$hi" "$ps" "$(echo "$bonds*$steps/$loop" | bc -l)" "$bpp" "$tot"
done
echo
echo "(bond evaluations/s counts each bond once; dlsm-solve evaluates every bond from both ends)"
echo
echo "Ratios (same run, medians of $repeats rounds):"
ratio() { # ratio LABEL A B TARGET
  if [[ -n $2 && -n $3 ]]; then
    printf '  %-58s %6.2f   (target %s)\n' "$1" "$(echo "$2/$3" | bc -l)" "$4"
  fi
}
# one_layouts: the one-core layouts ("1x1@cpu0" ...; "1x1" unpinned)
one_layouts=()
for cpu in "${cpus[@]}"; do one_core "$cpu"; one_layouts+=("1x1$at_"); done
for c in "${sizes[@]}"; do
  n=$((c * c * c))
  lmp2=$(get lammps harmonic "$n" 2x1 6)
  for lay in "${one_layouts[@]}"; do
    on=${lay#1x1}; on=${on:+ on ${on#@}}
    lmp1=$(get lammps harmonic "$n" "$lay" 6)
    ratio "N=$n full DLSM / LAMMPS, 1 core$on" "$(get dlsm full "$n" "$lay" 6)" "$lmp1" ">= 2"
    ratio "N=$n normal springs / LAMMPS, 1 core$on" "$(get dlsm normal "$n" "$lay" 6)" "$lmp1" ">= 4"
  done
  ratio "N=$n full DLSM 2 ranks / LAMMPS 2 ranks" "$(get dlsm full "$n" 2x1 6)" "$lmp2" ">= 2"
  ratio "N=$n normal springs 2 ranks / LAMMPS 2 ranks" "$(get dlsm normal "$n" 2x1 6)" "$lmp2" ">= 4"
  for mode in full normal; do
    # the one-core rates of the CPUs summed (unpinned: twice the one run's)
    sum1=0
    for lay in "${one_layouts[@]}"; do
      p=$(get dlsm $mode "$n" "$lay" 6)
      [[ -n $p ]] && sum1=$(echo "$sum1+$p" | bc -l)
    done
    (( ${#one_layouts[@]} == 1 )) && sum1=$(echo "2*$sum1" | bc -l)
    p2t=$(get dlsm $mode "$n" 1x2 6)
    p2r=$(get dlsm $mode "$n" 2x1 6)
    [[ $sum1 != 0 ]] && ratio "N=$n $mode: efficiency 1 -> 2 threads" "$p2t" "$sum1" ">= 0.9"
    [[ $sum1 != 0 ]] && ratio "N=$n $mode: efficiency 1 -> 2 ranks" "$p2r" "$sum1" ">= 0.9"
  done
  if [[ -n $(get dlsm-base full "$n" "${one_layouts[0]}" 6) ]]; then
    for mode in full normal; do
      for lay in "${one_layouts[@]}" 1x2 2x1; do
        ratio "N=$n $mode $lay: speed-up over the baseline" "$(get dlsm $mode "$n" $lay 6)" \
          "$(get dlsm-base $mode "$n" $lay 6)" "> 1"
      done
    done
  fi
  for mode in full normal; do
    b=$(get dlsm $mode "$n" "${one_layouts[0]}" 8)
    [[ -n $b ]] && printf '  %-58s %6.0f   (target <= 250; LAMMPS %.0f)\n' "N=$n $mode: bytes/particle, 1 rank" \
      "$b" "$(get lammps harmonic "$n" "${one_layouts[0]}" 8)"
  done
done
