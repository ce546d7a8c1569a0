#!/usr/bin/env bash
# Builds the paper's models (examples/README.md) into OUTDIR, one folder per model.
#
#   examples/build_all.sh OUTDIR [--small]
#
# --small builds the versions that run in seconds (a few thousand particles); without it the
# paper-size models are built (up to 2.5 M particles, about 1 GB of memory for the blast).
# The dlsm binary is $DLSM if set, else `dlsm` on PATH. Existing model folders in OUTDIR are
# overwritten (--force). Generated particles.h5 files are not to be committed.
set -euo pipefail

usage() {
    echo "usage: $0 OUTDIR [--small]" >&2
    exit 2
}
[[ $# -ge 1 && $# -le 2 ]] || usage
out=$1
small=()
if [[ $# -eq 2 ]]; then
    [[ $2 == --small ]] || usage
    small=(--small)
fi

dlsm=${DLSM:-dlsm}
if ! command -v "$dlsm" >/dev/null 2>&1; then
    echo "$0: cannot find the dlsm binary '$dlsm' (set DLSM=/path/to/dlsm or put it on PATH)" >&2
    exit 1
fi
here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
mkdir -p "$out"

build() {
    local name=$1
    shift
    echo "== $name"
    "$dlsm" model "$@" "${small[@]}" -o "$out/$name" --force
}

# A brittle tension bar (the README demo): 4,000 particles, breaks within its default run.
build tension-bar box --load tension
# Brazilian disc, the paper's model C (157,200 particles); --small: model A (2,445).
if [[ ${#small[@]} -eq 0 ]]; then
    build brazilian-disc brazilian-disc --particles 157200
else
    build brazilian-disc brazilian-disc
fi
# TBM cutter slab, 400,000 particles, dt 1e-7 s, 10 ms.
build tbm-cutter tbm-cutter
# Image-based uniaxial specimens, tension and compression.
build uniaxial-tension uniaxial-image --image "$here/uniaxial-image/granite.pgm" --load tension
build uniaxial-compression uniaxial-image --image "$here/uniaxial-image/granite.pgm" \
    --load compression
# Blast near a tunnel: the four weak-layer cases at 30.23 MPa, and the stiffest and softest
# at 151.15 MPa.
for ratio in 1.0 0.5 0.1 0.01; do
    build "blast-tunnel-r$ratio" blast-tunnel --weak-ratio "$ratio"
done
for ratio in 1.0 0.01; do
    build "blast-tunnel-r$ratio-high" blast-tunnel --weak-ratio "$ratio" --peak 151.15e6
done

for dir in "$out"/*/; do
    "$dlsm" validate "$dir" >/dev/null
done
echo "all models built and validated in $out"
