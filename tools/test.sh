#!/usr/bin/env bash
# Quick start, command 2: the same set-up, then build with tests and run the whole suite (ctest).
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/setup.sh"
srtc_install_packages
srtc_build -DSRTC_BUILD_TESTS=ON -DSRTC_BUILD_BENCHMARKS=ON
cd "$SRTC_ROOT/build"
ctest --output-on-failure -j "$(srtc_jobs)" --timeout 1200 "$@"
