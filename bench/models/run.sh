#!/usr/bin/env bash
# The paper's models at the block's speed (issue 23; never part of the test run): each of the
# paper's builders at about the same particle count as a size-matched elastic box, run whole
# (shortened with --steps) in the same rounds, and per model
#   - particle-steps/s of the step loop (dlsm-solve's "step loop" figure) and its ratio to the box;
#   - the same split at the first broken bond (dlsm-solve's "phases:" line: the elastic phase up
#     to the first history row counting a broken bond, the fracture phase after it; history rows
#     every steps/50 here, so the split is good to 2 % of the run);
#   - the kernel classification the solver logs (vector / scalar structured / general loops).
# Also the bond laws (elastic, brittle, bilinear, trilinear, nonlinear) on the box (in tension)
# and on the disc. Ratios are printed last; only rates measured in the same rounds compare (this
# machine's speed drifts by tens of percent within minutes).
#   bench/models/run.sh [BUILD_DIR]    (default build/bench; configured and built if missing)
# Environment:
#   DLSM_MODELS_PARTICLES  target particle count (default 20000; e.g. 1000000 for the large size)
#   DLSM_MODELS_STEPS      steps per run (default 600: ~2-5 s per run at 20k on this machine)
#   DLSM_MODELS_REPEATS    rounds (default 3); each row reports the median round
#   DLSM_MODELS_LAYOUT     ranks x threads, "1x2" (default), "2x1", or "1x1" (then pinned with
#                          taskset to DLSM_MODELS_CPU, default 0, as bench/solver/run.sh pins)
#   DLSM_MODELS_ONLY       space-separated case names to run (default all; "box" always runs)
#   DLSM_MODELS_BASELINE   path of another dlsm-solve (e.g. a build of the commit before): each
#                          case also runs with it, in the same rounds (rows "NAME@base"), and
#                          the speed-ups over it are printed
#   DLSM_SIMD              passed to dlsm-solve (avx512, avx2, base, none)
# Failure comes early on purpose: the box is pulled at 4 /s and the disc's platens move at
# 0.2 m/s (the builders' quasi-static defaults would take ~10^4 steps to the first break), so that
# at 600 steps the first bonds break after about 3/4 of the run (box, disc; the cutter, the image
# specimen and the tunnel break within their first 2 %).
set -euo pipefail
cd "$(dirname "$0")/../.."
root=$PWD
build=$(realpath -m "${1:-${DLSM_BUILD_DIR:-build/bench}}")
target=${DLSM_MODELS_PARTICLES:-20000}
steps=${DLSM_MODELS_STEPS:-600}
repeats=${DLSM_MODELS_REPEATS:-3}
layout=${DLSM_MODELS_LAYOUT:-1x2}
only=${DLSM_MODELS_ONLY:-}
baseline=${DLSM_MODELS_BASELINE:-}
ranks=${layout%x*} threads=${layout#*x}
if [[ $(id -u) -eq 0 ]]; then export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1; fi
export OMP_PROC_BIND=false OMP_WAIT_POLICY=active
pin=()
if [[ $layout == 1x1 ]] && command -v taskset >/dev/null; then
  pin=(taskset -c "${DLSM_MODELS_CPU:-0}")
fi

echo "== building (${build})"
if [[ ! -x $build/solver/dlsm-solve || ! -x $build/client/dlsm ]]; then
  if [[ $build == "$root/build/bench" ]]; then
    cmake --preset bench >/dev/null
  else
    cmake -S . -B "$build" -DCMAKE_BUILD_TYPE=Release -DDLSM_NATIVE=ON -DDLSM_BUILD_TESTS=OFF >/dev/null
  fi
fi
targets=(dlsm-solve)
[[ -x $build/client/dlsm && ${DLSM_BENCH_BUILD_CLIENT:-0} != 1 ]] || targets+=(dlsm)
# (DLSM_MODELS_NO_BUILD=1: the binaries as they are, e.g. copies outside a build tree)
[[ ${DLSM_MODELS_NO_BUILD:-0} == 1 ]] || cmake --build "$build" -j2 --target "${targets[@]}" >/dev/null
dlsm=$build/client/dlsm
solve=$build/solver/dlsm-solve

work=$(mktemp -d /tmp/dlsm-models-bench-XXXXXX)
trap 'rm -rf "$work"' EXIT

# The box's cells for the target count: n x n x n.
c=$(awk -v t="$target" 'BEGIN {printf "%d", t ^ (1 / 3) + 0.5}')
image=$root/examples/uniaxial-image/granite.png
# name|builder and its arguments (each gets --steps, --frames 0 and -o)
cases=("box|box --cells $c $c $c --load none --law elastic")
for law in brittle bilinear trilinear nonlinear; do
  cases+=("box-$law|box --cells $c $c $c --load tension --strain-rate 4 --law $law")
done
for law in elastic brittle bilinear trilinear nonlinear; do
  cases+=("disc-$law|brazilian-disc --particles $target --law $law --platen-velocity 0.2")
done
cases+=("tbm-cutter|tbm-cutter --particles $target")
cases+=("uniaxial-image|uniaxial-image -i $image --particles $target --velocity 2")
cases+=("blast-tunnel|blast-tunnel --particles $target")

selected=()
for cs in "${cases[@]}"; do
  name=${cs%%|*}
  if [[ -z $only || $name == box || " $only " == *" $name "* ]]; then selected+=("$cs"); fi
done

echo "== building the models (~$target particles, $steps steps, $repeats rounds, $layout)"
declare -A particles=() kernels=()
for cs in "${selected[@]}"; do
  name=${cs%%|*} args=${cs#*|}
  m=$work/$name
  # shellcheck disable=SC2086 # (args: a word list)
  "$dlsm" model $args --steps "$steps" --frames 0 -o "$m" >"$work/$name.build" 2>&1 ||
    { echo "bench: building $name failed:" >&2; cat "$work/$name.build" >&2; exit 1; }
  # History rows every steps/50 (the phase split's resolution), progress at the end only.
  h=$(( steps / 50 )); (( h >= 1 )) || h=1
  sed -i -E 's/"history_interval": [0-9]+/"history_interval": '"$h"'/; s/"progress_interval": [0-9]+/"progress_interval": '"$steps"'/' "$m/model.json"
  # (the cut is a separate step, outside the timed loop)
  [[ $ranks == 1 ]] || "$solve" cut "$m" --ranks "$ranks" >/dev/null
  particles[$name]=$(sed -n 's/.*written: \([0-9]*\) particles.*/\1/p' "$work/$name.build")
done

rows=() # name|round|loop_s|elastic_steps|elastic_s|fracture_steps|fracture_s
for round in $(seq "$repeats"); do
  echo "   -- round $round"
  for cs in "${selected[@]}"; do
   for code in new ${baseline:+base}; do
    model=${cs%%|*}
    name=$model bin=$solve
    [[ $code == base ]] && name=$model@base bin=$baseline
    particles[$name]=${particles[$model]}
    log=$work/$name-$round.log
    if [[ $ranks == 1 ]]; then
      OMP_NUM_THREADS=$threads "${pin[@]}" "$bin" "$work/$model" -o "$work/out-$model" \
        --threads "$threads" -q 2>"$log" || { cat "$log" >&2; exit 1; }
    else
      mpirun --oversubscribe --bind-to none -x OMP_NUM_THREADS="$threads" -np "$ranks" \
        "$bin" "$work/$model" -o "$work/out-$model" --threads "$threads" -q 2>"$log" ||
        { cat "$log" >&2; exit 1; }
    fi
    loop=$(sed -n 's/.*step loop \([0-9.e+-]*\) s.*/\1/p' "$log" | tail -1)
    [[ -n $loop ]] || { echo "bench: dlsm-solve failed ($name):" >&2; cat "$log" >&2; exit 1; }
    es=$steps et=$loop fs=0 ft=0
    if grep -q 'phases: first broken bond' "$log"; then
      read -r es et fs ft < <(sed -n 's/.*elastic \([0-9]*\) steps \([0-9.e+-]*\) s .*fracture \([0-9]*\) steps \([0-9.e+-]*\) s .*/\1 \2 \3 \4/p' "$log" | tail -1)
    fi
    kernels[$name]=$(sed -n 's/.*kernels: \([0-9]*\) of \([0-9]*\) particles in the \([a-z0-9]*\) vector kernels, \([0-9]*\) more in the scalar.*/\1 of \2 vector (\3), \4 scalar structured, rest general/p' "$log" | head -1)
    rows+=("$name|$round|$loop|$es|$et|$fs|$ft")
    printf '   %-21s %7d particles  step loop %7.3f s  %.3g particle-steps/s\n' "$name" \
      "${particles[$name]}" "$loop" "$(echo "${particles[$name]}*$steps/$loop" | bc -l)"
    rm -rf "$work/out-$model"
   done
  done
done
# every case name, the baseline's after each
names=()
for cs in "${selected[@]}"; do
  names+=("${cs%%|*}")
  [[ -n $baseline ]] && names+=("${cs%%|*}@base")
done

median() { printf '%s\n' "$@" | sort -g | awk '{v[NR] = $1} END {print (NR % 2) ? v[(NR + 1) / 2] : (v[NR / 2] + v[NR / 2 + 1]) / 2}'; }
# rate NAME FIELD: the median over the rounds of particles x steps / seconds of a phase
# (FIELD: all, elastic, fracture; empty when the phase has no steps)
declare -A rate=()
for name in "${names[@]}"; do
  n=${particles[$name]}
  all=() el=() fr=()
  for r in "${rows[@]}"; do
    IFS='|' read -r nm _ loop es et fs ft <<<"$r"
    [[ $nm == "$name" ]] || continue
    all+=("$(echo "$n*$steps/$loop" | bc -l)")
    (( es > 0 )) && [[ $et != 0 ]] && el+=("$(echo "$n*$es/$et" | bc -l)")
    (( fs > 0 )) && [[ $ft != 0 ]] && fr+=("$(echo "$n*$fs/$ft" | bc -l)")
  done
  rate[$name,all]=$(median "${all[@]}")
  rate[$name,elastic]=$( ((${#el[@]})) && median "${el[@]}" || echo "")
  rate[$name,fracture]=$( ((${#fr[@]})) && median "${fr[@]}" || echo "")
  # the last round's split (steps), for the table
  rate[$name,split]=""
  for r in "${rows[@]}"; do
    IFS='|' read -r nm _ _ es _ fs _ <<<"$r"
    if [[ $nm == "$name" ]]; then rate[$name,split]="$es+$fs"; fi
  done
done

fmt() { [[ -n $1 ]] && printf '%.3g' "$1" || printf -- '-'; }
ratio() { [[ -n $1 && -n $2 ]] && printf '%.2f' "$(echo "$1/$2" | bc -l)" || printf -- '-'; }
echo
echo "| case | particles | steps elastic+fracture | particle-steps/s | elastic phase | fracture phase | kernels (log) |"
echo "|---|---|---|---|---|---|---|"
for name in "${names[@]}"; do
  printf '| %s | %s | %s | %s | %s | %s | %s |\n' "$name" "${particles[$name]}" "${rate[$name,split]}" \
    "$(fmt "${rate[$name,all]}")" "$(fmt "${rate[$name,elastic]}")" "$(fmt "${rate[$name,fracture]}")" \
    "${kernels[$name]:-?}"
done
echo
echo "Ratios to the elastic box (${particles[box]} particles; same rounds, medians of $repeats, $layout):"
printf '  %-21s %8s %8s %8s\n' case whole elastic fracture
for name in "${names[@]}"; do
  [[ $name == box || $name == box@base ]] && continue
  box=${rate[box,all]}
  [[ $name == *@base ]] && box=${rate[box@base,all]}
  printf '  %-21s %8s %8s %8s\n' "$name" "$(ratio "${rate[$name,all]}" "$box")" \
    "$(ratio "${rate[$name,elastic]}" "$box")" "$(ratio "${rate[$name,fracture]}" "$box")"
done
echo "  (targets: elastic >= 0.8, fracture >= 0.5)"
echo "Softening laws against brittle on the same model (whole run; target >= 0.8):"
for model in box disc; do
  for law in bilinear trilinear nonlinear; do
    for at in "" ${baseline:+@base}; do
      [[ -n ${rate[$model-$law$at,all]:-} && -n ${rate[$model-brittle$at,all]:-} ]] || continue
      printf '  %-21s %8s\n' "$model-$law$at" \
        "$(ratio "${rate[$model-$law$at,all]}" "${rate[$model-brittle$at,all]}")"
    done
  done
done
if [[ -n $baseline ]]; then
  echo "Speed-up over the baseline ($baseline), same rounds:"
  printf '  %-21s %8s %8s %8s\n' case whole elastic fracture
  for cs in "${selected[@]}"; do
    name=${cs%%|*}
    printf '  %-21s %8s %8s %8s\n' "$name" "$(ratio "${rate[$name,all]}" "${rate[$name@base,all]}")" \
      "$(ratio "${rate[$name,elastic]}" "${rate[$name@base,elastic]}")" \
      "$(ratio "${rate[$name,fracture]}" "${rate[$name@base,fracture]}")"
  done
fi
