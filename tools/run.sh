#!/usr/bin/env bash
# Quick start, command 1: install what is missing, build Release into build/, and run the main
# job (`srtc pipeline`) on the embedded default configuration examples/metis-lite.yaml, writing
# into matrices/. Extra arguments go to `srtc pipeline` (e.g. a configuration file).
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/setup.sh"
srtc_install_packages
srtc_build -DSRTC_BUILD_TESTS=OFF -DSRTC_BUILD_BENCHMARKS=OFF
cd "$SRTC_ROOT"
if [ $# -eq 0 ]; then set -- examples/metis-lite.yaml; fi
exec build/bin/srtc pipeline "$@" --out matrices
