#!/usr/bin/env bash
# Fuzzes every decoder of outside bytes with libFuzzer under ASan+UBSan for a
# bounded time each (FUZZ_SECONDS, default 20) and prints the executions per
# target. The targets are built in the one sanitizer build dir that
# scripts/sanitize.sh also runs the tests of (build-asan, configured from
# cmake/sanitize-build.cmake), so the two share their objects.
# Crashes are kept in build-asan/crashes/ and fail the run; a crash input
# belongs in tests/fuzz/regressions/NAME/ once fixed (every run replays it).
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
build_dir="${WAYMARK_SANITIZE_BUILD_DIR:-$root/build-asan}"
seconds="${FUZZ_SECONDS:-20}"
jobs="${WAYMARK_JOBS:-2}"
export CCACHE_BASEDIR="$root" CCACHE_NOHASHDIR=1
start=$(date +%s)

cmake -S "$root" -B "$build_dir" -G Ninja -C "$root/cmake/sanitize-build.cmake" >/dev/null
mapfile -t targets < "$build_dir/tests/fuzz/targets.txt"
cmake --build "$build_dir" -j "$jobs" --target fuzz_seeds fuzz_store_seeds fuzz_core_seeds \
  fuzz_server_seeds fuzz_link_seeds "${targets[@]/#/fuzz_}"
built=$(date +%s)

seeds="$build_dir/seeds"
corpus="$build_dir/corpus"
for writer in fuzz_seeds fuzz_store_seeds fuzz_core_seeds fuzz_server_seeds fuzz_link_seeds; do
  "$build_dir/tests/fuzz/$writer" "$seeds"
done
mkdir -p "$build_dir/crashes"
total=0
for t in "${targets[@]}"; do
  mkdir -p "$corpus/$t" "$seeds/$t"
  dirs=("$corpus/$t" "$seeds/$t")
  [ -d "$root/tests/fuzz/regressions/$t" ] && dirs+=("$root/tests/fuzz/regressions/$t")
  log="$build_dir/fuzz-$t.log"
  "$build_dir/tests/fuzz/fuzz_$t" -max_total_time="$seconds" -max_len=65536 -rss_limit_mb=2048 \
    -malloc_limit_mb=1024 -timeout=10 -print_final_stats=1 \
    -artifact_prefix="$build_dir/crashes/$t-" "${dirs[@]}" 2>"$log" || {
    echo "fuzz.sh: $t FAILED; last lines of its log:" >&2
    tail -n 30 "$log" >&2
    exit 1
  }
  runs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -n 1)
  cov=$(grep -oE 'cov: [0-9]+' "$log" | tail -n 1 | cut -d' ' -f2)
  echo "fuzz.sh: $t: ${runs:-?} executions in ${seconds}s, coverage ${cov:-?} edges, no failure" >&2
  total=$((total + ${runs:-0}))
done
echo "fuzz.sh: ${#targets[@]} decoders fuzzed for ${seconds}s each, $total executions, no failure" \
  "(build $((built - start)) s, fuzzing $(($(date +%s) - built)) s)" >&2
