#!/usr/bin/env bash
# Fuzzes every decoder of outside bytes with libFuzzer under ASan+UBSan for a
# bounded time each (FUZZ_SECONDS, default 20). Crashes are kept in
# build-fuzz/crashes/ and fail the run.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
build_dir="$root/build-fuzz"
seconds="${FUZZ_SECONDS:-20}"
targets=(kitti nclt pcd ply las trajectory tile cloud_blob signed_link)
export CCACHE_BASEDIR="$root" CCACHE_NOHASHDIR=1

CC=clang CXX=clang++ cmake -S "$root" -B "$build_dir" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DWAYMARK_FUZZ=ON -DWAYMARK_SANITIZE=address,undefined -DWAYMARK_BUILD_BENCH=OFF \
  -DWAYMARK_BUILD_SERVER=OFF >/dev/null
cmake --build "$build_dir" -j 2 --target fuzz_seeds fuzz_store_seeds fuzz_link_seeds "${targets[@]/#/fuzz_}"

corpus="$build_dir/corpus"
"$build_dir/tests/fuzz/fuzz_seeds" "$build_dir/seeds"
"$build_dir/tests/fuzz/fuzz_store_seeds" "$build_dir/seeds"
"$build_dir/tests/fuzz/fuzz_link_seeds" "$build_dir/seeds"
mkdir -p "$build_dir/crashes"
for t in "${targets[@]}"; do
  mkdir -p "$corpus/$t" "$build_dir/seeds/$t"
  echo "fuzz.sh: fuzzing $t for ${seconds}s" >&2
  "$build_dir/tests/fuzz/fuzz_$t" -max_total_time="$seconds" -max_len=65536 -rss_limit_mb=2048 \
    -malloc_limit_mb=1024 -timeout=10 -print_final_stats=0 \
    -artifact_prefix="$build_dir/crashes/$t-" "$corpus/$t" "$build_dir/seeds/$t" 2>"$build_dir/fuzz-$t.log" || {
    echo "fuzz.sh: $t FAILED; last lines of its log:" >&2
    tail -n 30 "$build_dir/fuzz-$t.log" >&2
    exit 1
  }
  grep -E '^#[0-9]+.*(DONE|pulse)' "$build_dir/fuzz-$t.log" | tail -n 1 >&2 || true
done
echo "fuzz.sh: ${#targets[@]} decoders fuzzed for ${seconds}s each, no failure" >&2
