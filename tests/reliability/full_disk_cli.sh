#!/usr/bin/env bash
# Real full disk for the CLI (issue 11): the outputs of calibrate, cm (HDF5, FITS), imat, geometry,
# validate and analyze --json-out live on a small tmpfs; each command reruns with the disk filled to
# leave F KiB. A run that fits must exit 0 (validate: 0 or 6); one that does not must exit 5 with
# "No space left on device" (or `cm`'s own up-front "free some space"), every file of the earlier
# runs byte-identical and no temporary left.
# Usage: full_disk_cli.sh SRTC WORKDIR. Exit 77 (skipped) where no tmpfs can be mounted (not root).
set -u
S=$1; W=$2
M="$W/mnt"
mkdir -p "$M"
umount "$M" 2>/dev/null
if [ "$(id -u)" -ne 0 ] || ! mount -t tmpfs -o size=16m tmpfs "$M" 2>/dev/null; then
  echo "skipped: cannot mount a tmpfs here (root with CAP_SYS_ADMIN needed)"; exit 77
fi
trap 'cd /; umount -l "$M"' EXIT
cd "$M" && mkdir -p dump
printf 'name: tiny\nwfs:\n  n_subapertures: 16\n  pixels_per_subaperture: 2\n  n_threads: 1\nm4:\n  pitch_m: 2.8125\n  actuators_per_petal: 28\nreconstruction:\n  alpha: 0.1\nvalidation:\n  n_frames: 20\n  warmup_frames: 5\n' > tiny.yaml
declare -A C=(
  [calibrate]="calibrate tiny.yaml --out cal"
  [cm_h5]="cm tiny.yaml --calibration cal --rotation-deg 10 --out cm.h5"
  [cm_fits]="cm tiny.yaml --calibration cal --rotation-deg 10 --out cm.fits"
  [imat]="imat tiny.yaml --force --out imat"
  [geometry]="geometry tiny.yaml --out geo"
  [validate]="validate tiny.yaml --cm cm.h5 --calibration cal --out val --dump-residuals dump/r.fits"
  [analyze]="analyze --phase dump/r.fits --pupil dump/r_pupil.fits --pixel-scale-m 1.25 --json-out analyze.json")
ORDER="calibrate cm_h5 cm_fits imat geometry validate analyze"
ok() { [ "$2" -eq 0 ] || { [ "$1" = validate ] && [ "$2" -eq 6 ]; }; }
for c in $ORDER; do
  $S ${C[$c]} > "$W/log.txt" 2>&1; rc=$?
  ok "$c" "$rc" || { echo "baseline $c: exit $rc"; cat "$W/log.txt"; exit 1; }
done
total=0; fit=0; bad=0
for c in $ORDER; do
  for free in 0 16 256 1024; do
    rm -f fill
    find . -type f | sort | xargs md5sum > "$W/before.md5"
    avail=$(df -k --output=avail . | tail -1); n=$((avail - free))
    [ "$n" -gt 0 ] && dd if=/dev/zero of=fill bs=1k count="$n" 2>/dev/null
    $S ${C[$c]} > "$W/log.txt" 2>&1; rc=$?
    rm -f fill
    total=$((total + 1))
    if ok "$c" "$rc"; then fit=$((fit + 1)); continue; fi
    find . -type f | sort | xargs md5sum > "$W/after.md5"
    tmp=$(find . -name '*.tmp.*' | wc -l)
    if [ "$rc" -ne 5 ] || ! cmp -s "$W/before.md5" "$W/after.md5" || [ "$tmp" -ne 0 ] ||
       ! grep -qE "No space left on device|free some space" "$W/log.txt"; then
      bad=$((bad + 1))
      echo "FAIL $c with ${free} KiB free: exit $rc, temporaries $tmp: $(tail -1 "$W/log.txt")"
      diff "$W/before.md5" "$W/after.md5" | head -6
    fi
  done
done
echo "full disk: $total runs, $fit fitted, $((total - fit - bad)) refused cleanly, $bad wrong"
[ "$bad" -eq 0 ]
