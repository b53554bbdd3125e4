#!/usr/bin/env bash
# Shared set-up of tools/run.sh and tools/test.sh: installs the Debian 12 packages srtc needs
# when any is missing (apt-get, as root; no network is used when all are present) and
# configures + builds into build/.
#   source tools/setup.sh; srtc_install_packages; srtc_build <cmake args...>
set -euo pipefail

SRTC_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
SRTC_PACKAGES=(
  build-essential cmake pkg-config git
  libeigen3-dev libsuitesparse-dev liblapacke-dev libopenblas-dev libopenblas0-pthread
  libhdf5-dev libcli11-dev libfftw3-dev libcfitsio-dev libyaml-cpp-dev nlohmann-json3-dev
  libgtest-dev libgmock-dev libbenchmark-dev libplplot-dev plplot-driver-cairo
  zlib1g-dev  # tests/io/plot_test.cpp decodes the PNGs it renders (also a dependency of libhdf5-dev)
  libopenmpi-dev openmpi-bin
  python3 python3-h5py python3-astropy  # tests/python: a CM read with h5py and astropy alone
  # The Python module `srtc` (python/; optional: built when pybind11 and the Python headers are
  # found) and its pytest tests (tests/python/test_*.py).
  pybind11-dev python3-pybind11 python3-dev python3-numpy python3-pytest
)
# The CI gates of tools/ci_extra.sh: clang with libFuzzer (libclang-rt-14-dev holds
# libclang_rt.fuzzer, only a Recommends of clang-14). The sanitizer build uses gcc (libasan8 and
# libubsan1 come with build-essential's gcc-12).
SRTC_CI_PACKAGES=(clang libclang-rt-14-dev)

# srtc_install_packages [extra packages...]: SRTC_PACKAGES and the extra ones.
srtc_install_packages() {
  local missing=()
  for p in "${SRTC_PACKAGES[@]}" "$@"; do
    if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
      missing+=("$p")
    fi
  done
  if ((${#missing[@]})); then
    echo "srtc: installing missing Debian packages: ${missing[*]}" >&2
    local sudo=""
    [ "$(id -u)" -eq 0 ] || sudo="sudo"
    $sudo apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}"
  fi
}

srtc_jobs() { nproc 2>/dev/null || echo 2; }

# SRTC_WERROR=ON in the environment (.ci/run sets it) makes every compiler warning an error
# (-DSRTC_WERROR=ON) in build/ and in the builds of tools/ci_extra.sh; default OFF.
srtc_werror() { echo "-DSRTC_WERROR=${SRTC_WERROR:-OFF}"; }

srtc_build() {
  cmake -S "$SRTC_ROOT" -B "$SRTC_ROOT/build" -DCMAKE_BUILD_TYPE=Release "$(srtc_werror)" "$@" >/dev/null
  cmake --build "$SRTC_ROOT/build" -j "$(srtc_jobs)"
}
