#!/usr/bin/env bash
# Installs the Debian 12 packages dlsm needs (nothing is downloaded at build time).
#   scripts/install-deps.sh [build|test]
#   build: compilers and libraries (enough for the demo)
#   test:  build + the tools the test suite drives (OpenSSH server, ParaView's pvpython, h5py)
# Idempotent: packages already installed are left alone; uses sudo when not root.
set -euo pipefail

BUILD_PACKAGES=(
  build-essential cmake pkg-config
  libopenmpi-dev openmpi-bin                 # MPI (dlsm-solve, MPI tests)
  libzmq3-dev cppzmq-dev                     # daemon <-> client transport
  nlohmann-json3-dev libcli11-dev            # model.json, command lines
  libhdf5-dev hdf5-tools                     # particle and result files
  libssh-dev libssl-dev                      # SSH tunnel; SHA-256
  libspdlog-dev libfmt-dev                   # logs
  libpng-dev                                 # PNG images for the microstructure builder
  catch2                                     # unit tests (Catch2 v2)
  gnuplot-nox                                # PNG plots of the histories
)
TEST_PACKAGES=(
  openssh-server openssh-client              # a real sshd for the SSH tunnel tests
  paraview python3-paraview                  # pvpython opens the merged XDMF in a test
  python3-h5py python3-numpy                 # result checks
  procps                                     # ps/pgrep for process-group checks
  clang libclang-rt-14-dev                   # scripts/fuzz.sh: libFuzzer + ASan/UBSan (preset "fuzz")
  clang-format                               # scripts/check-format.sh (.clang-format; run by test.sh)
  clang-tidy                                 # scripts/check-tidy.sh (.clang-tidy; run by test.sh)
  slurm-wlm munge                            # a real Slurm (tests/support/slurm_cluster) for the Slurm backend's tests
)

mode=${1:-build}
packages=("${BUILD_PACKAGES[@]}")
if [[ $mode == test ]]; then packages+=("${TEST_PACKAGES[@]}"); fi

missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if ((${#missing[@]} == 0)); then
  echo "install-deps: all ${#packages[@]} packages present"
  exit 0
fi
SUDO=""
if [[ $(id -u) -ne 0 ]]; then SUDO=sudo; fi
echo "install-deps: installing ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
