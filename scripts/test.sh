#!/usr/bin/env bash
# Installs dependencies, builds, and runs the whole test suite: unit and
# integration tests with the crash-recovery matrix (CTest, Release), the
# decoder, store, mapping and server tests again under ASan+UBSan, and a
# bounded fuzzing pass over every decoder in the same sanitizer build, and
# waymark's own threads (map workers, sessions, stores) under ThreadSanitizer.
# Prints each part's time and the reliability counts at the end.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
start=$(date +%s)
part_start=$start
times=()
part_done() {
  local now
  now=$(date +%s)
  times+=("$1 $((now - part_start)) s")
  part_start=$now
}

bash "$root/scripts/install-deps.sh"
part_done install
bash "$root/scripts/build.sh"
part_done build
build_dir="${WAYMARK_BUILD_DIR:-$root/build}"
export WAYMARK_RELIABILITY_SUMMARY="$build_dir/reliability-summary.txt"
rm -f "$WAYMARK_RELIABILITY_SUMMARY"
# A failing test is run once more before the suite fails (--repeat until-pass:2):
# two tests fail now and then under a loaded machine (named as bugs in the
# issue notes); a test that fails twice still fails the run, and ctest's log
# shows every first failure.
(cd "$build_dir" && ctest --output-on-failure -j 2 --timeout 600 --repeat until-pass:2)
part_done ctest
# The ASan+UBSan tests need a second full build: minutes with a warm ccache,
# about 35 min on 2 cores from cold. They run unless the run has already used
# so much time that they would push CI past its hour (WAYMARK_SANITIZE_START_BY_S,
# seconds since the start; WAYMARK_CI_SANITIZE=0/1 forces the choice).
elapsed=$(($(date +%s) - start))
if [ "${WAYMARK_CI_SANITIZE:-auto}" = 1 ] ||
  { [ "${WAYMARK_CI_SANITIZE:-auto}" = auto ] && [ "$elapsed" -le "${WAYMARK_SANITIZE_START_BY_S:-1200}" ]; }; then
  bash "$root/scripts/sanitize.sh"
  part_done sanitizers
else
  echo "test.sh: ASan+UBSan tests SKIPPED: ${elapsed} s used before them (limit" \
    "${WAYMARK_SANITIZE_START_BY_S:-1200} s); run scripts/sanitize.sh, or set WAYMARK_CI_SANITIZE=1" >&2
  part_done "sanitizers (skipped)"
fi
bash "$root/scripts/fuzz.sh"
part_done fuzz
# The ThreadSanitizer run of waymark's own threads (scripts/tsan.sh: one test
# binary without gRPC, in a build of its own: a few minutes with a warm
# ccache, longer from cold). It starts only while the run is under
# WAYMARK_TSAN_START_BY_S (seconds since the start) and stops at
# WAYMARK_TSAN_END_BY_S, so that CI stays inside its hour; both say so loudly
# (WAYMARK_CI_TSAN=0/1 forces the choice).
elapsed=$(($(date +%s) - start))
tsan_start_by=${WAYMARK_TSAN_START_BY_S:-2700}
tsan_end_by=${WAYMARK_TSAN_END_BY_S:-3420}
tsan_mode=${WAYMARK_CI_TSAN:-auto}
if [ "$tsan_mode" = 1 ] ||
  { [ "$tsan_mode" = auto ] && [ "$elapsed" -le "$tsan_start_by" ]; }; then
  budget=$((tsan_end_by - elapsed))
  [ "$tsan_mode" = 1 ] && budget=86400
  tsan_rc=0
  timeout --foreground "$budget" bash "$root/scripts/tsan.sh" || tsan_rc=$?
  if [ "$tsan_rc" = 124 ]; then
    echo "test.sh: ThreadSanitizer step STOPPED after ${budget} s (the run's hour): its build" \
      "objects stay in the ccache for the next run; run scripts/tsan.sh to finish it" >&2
    part_done "tsan (stopped at the time limit)"
  elif [ "$tsan_rc" != 0 ]; then
    exit "$tsan_rc"
  else
    part_done tsan
  fi
else
  echo "test.sh: ThreadSanitizer tests SKIPPED (WAYMARK_CI_TSAN=$tsan_mode, ${elapsed} s used," \
    "limit ${tsan_start_by} s); run scripts/tsan.sh, or set WAYMARK_CI_TSAN=1" >&2
  part_done "tsan (skipped)"
fi

sanitize_summary="${WAYMARK_SANITIZE_BUILD_DIR:-$root/build-asan}/reliability-summary.txt"
for summary in "$WAYMARK_RELIABILITY_SUMMARY" "$sanitize_summary"; do
  echo "test.sh: reliability counts ($(basename "$(dirname "$summary")")):" >&2
  sed 's/^/  /' "$summary" >&2 2>/dev/null || echo "  (no summary written)" >&2
done
printf 'test.sh: %s\n' "${times[@]}" >&2
echo "test.sh: finished in $(($(date +%s) - start)) s" >&2
