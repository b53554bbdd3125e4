#!/usr/bin/env bash
# The CI gates after the main suite (issue 11, .ci/run calls it after tools/test.sh):
#   asan  the unit tests under AddressSanitizer + UndefinedBehaviorSanitizer: Debian's gcc,
#         build-asan/ (-DSRTC_SANITIZE=address,undefined, -O1), ctest on every test; UB, a
#         memory error or a leak (LeakSanitizer; third-party leaks: tests/lsan.supp) fails it.
#   fuzz  the libFuzzer targets of tests/fuzz (Debian's clang), build-fuzz/
#         (-DSRTC_BUILD_FUZZERS=ON): each target SRTC_FUZZ_SECONDS (default 60) s on its seeds
#         (tests/fuzz/corpus/<target> + the binary seeds srtc_fuzz_seeds writes), -timeout=10,
#         -rss_limit_mb=2048 (hdf5: valid files of any content, see tests/fuzz/README.md); any crash, sanitizer report, uncaught non-srtc exception, hang or
#         OOM fails it and leaves the input in build-fuzz/artifacts/.
# Both builds take -DSRTC_WERROR=$SRTC_WERROR (default OFF; .ci/run sets ON: a warning fails CI), and
# neither builds the Python module (-DSRTC_BUILD_PYTHON=OFF: tools/test.sh's build tests it).
# Usage: tools/ci_extra.sh [asan] [fuzz]    (both when none is given)
# Prints the time of each stage ("ci_extra: <stage> <s> s").
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/setup.sh"
srtc_install_packages "${SRTC_CI_PACKAGES[@]}"
cd "$SRTC_ROOT"

stages=("$@")
((${#stages[@]})) || stages=(asan fuzz)
jobs="$(srtc_jobs)"
fuzz_seconds="${SRTC_FUZZ_SECONDS:-60}"

# Sanitizer run-time options of both gates. halt_on_error: the first report fails the process.
export ASAN_OPTIONS="halt_on_error=1:abort_on_error=1:detect_leaks=1:detect_stack_use_after_return=1:strict_init_order=1"
export UBSAN_OPTIONS="halt_on_error=1:print_stacktrace=1"
export LSAN_OPTIONS="suppressions=$SRTC_ROOT/tests/lsan.supp:print_suppressions=0"

timed() {  # timed NAME command...: runs it and prints its wall time
  local name="$1" t0 rc=0
  shift
  t0=$(date +%s)
  "$@" || rc=$?
  echo "ci_extra: $name $(( $(date +%s) - t0 )) s (rc $rc)"
  return "$rc"
}

asan_gate() {
  timed asan-build bash -c "cmake -S '$SRTC_ROOT' -B '$SRTC_ROOT/build-asan' -DCMAKE_BUILD_TYPE=Release \
      -DSRTC_SANITIZE=address,undefined -DSRTC_BUILD_TESTS=ON -DSRTC_BUILD_BENCHMARKS=OFF -DSRTC_BUILD_PYTHON=OFF $(srtc_werror) >/dev/null && \
      cmake --build '$SRTC_ROOT/build-asan' -j $jobs"
  (cd "$SRTC_ROOT/build-asan" && timed asan-ctest ctest --output-on-failure -j "$jobs" --timeout 1800)
}

fuzz_gate() {
  local b="$SRTC_ROOT/build-fuzz"
  timed fuzz-build bash -c "CC=clang CXX=clang++ cmake -S '$SRTC_ROOT' -B '$b' -DCMAKE_BUILD_TYPE=Release \
      -DSRTC_BUILD_FUZZERS=ON -DSRTC_BUILD_TESTS=OFF -DSRTC_BUILD_BENCHMARKS=OFF -DSRTC_BUILD_PYTHON=OFF $(srtc_werror) >/dev/null && \
      cmake --build '$b' -j $jobs --target srtc_fuzzers"
  rm -rf "$b/seeds" && "$b/bin/srtc_fuzz_seeds" "$b/seeds"
  mkdir -p "$b/artifacts"
  local failed=0 t seeds
  for t in config fits cube hdf5; do
    # The first folder collects what this run finds (kept between local runs); the seeds follow.
    mkdir -p "$b/corpus/$t"
    seeds=()
    [ -d "tests/fuzz/corpus/$t" ] && seeds+=("tests/fuzz/corpus/$t")
    [ -d "$b/seeds/$t" ] && seeds+=("$b/seeds/$t")
    local dict=()
    [ -f "tests/fuzz/$t.dict" ] && dict=(-dict="tests/fuzz/$t.dict")
    timed "fuzz-$t" bash -c '"$@" > "'"$b/fuzz-$t.log"'" 2>&1' fuzz "$b/bin/srtc_${t}_fuzz" \
        -max_total_time="$fuzz_seconds" -timeout=10 -rss_limit_mb=2048 -malloc_limit_mb=2048 -print_final_stats=1 \
        -artifact_prefix="$b/artifacts/$t-" "${dict[@]}" "$b/corpus/$t" "${seeds[@]}" \
      || { failed=1; grep -v -E "^#|NEW_FUNC" "$b/fuzz-$t.log" | tail -n 60; }
    grep -E "^stat::number_of_executed_units|^Done" "$b/fuzz-$t.log" | sed "s/^/ci_extra: fuzz-$t: /" || true
  done
  return "$failed"
}

for s in "${stages[@]}"; do
  case "$s" in
    asan) asan_gate ;;
    fuzz) fuzz_gate ;;
    *) echo "tools/ci_extra.sh: unknown stage '$s' (asan, fuzz)" >&2; exit 2 ;;
  esac
done
