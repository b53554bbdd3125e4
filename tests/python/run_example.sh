#!/usr/bin/env bash
# ctest python_example_cm_for_angle: examples/python/cm_for_angle.py on the tiny system writes the
# CM that `srtc cm` writes for the same angle (data equal, bit for bit).
# Usage: run_example.sh SRTC PYTHON EXAMPLE WORK_DIR (PYTHONPATH at the build's module folder).
set -euo pipefail
srtc="$1" py="$2" example="$3" work="$4"
rm -rf "$work" && mkdir -p "$work" && cd "$work"
printf 'name: tiny\nwfs:\n  n_subapertures: 16\nm4:\n  pitch_m: 2.8125\n  actuators_per_petal: 28\nreconstruction:\n  alpha: 0.1\n' > tiny.yaml
"$srtc" calibrate tiny.yaml --out cal > /dev/null
out=$("$py" "$example" tiny.yaml cal 23.4 --shift-x-m 0.2 --out py/cm23.4.fits)
echo "$out"
grep -q "at 23.4 deg" <<< "$out"
"$srtc" cm tiny.yaml --calibration cal --rotation-deg 23.4 --shift-x-m 0.2 --out cli/cm23.4.fits > /dev/null
"$py" - <<'PY'
import sys
import numpy as np
import srtc
a, b = srtc.read_cm("py/cm23.4.fits"), srtc.read_cm("cli/cm23.4.fits")
same = np.array_equal(a.data, b.data) and a.rotation_deg == b.rotation_deg == 23.4
same = same and a.misregistration.shift_x_m == b.misregistration.shift_x_m == 0.2
sys.exit(0 if same else "the example's CM differs from srtc cm's")
PY
