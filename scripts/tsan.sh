#!/usr/bin/env bash
# Runs waymarkd's concurrent tests under ThreadSanitizer (clang): sessions
# streaming in parallel with background tiling and watchers, the session
# pipeline's worker and queue, uploads killed and resumed, the SIGTERM drain,
# clients that never read. ThreadSanitizer cannot share a build with
# AddressSanitizer, so this is a build dir of its own (build-tsan, from
# cmake/tsan-build.cmake) of the server library, waymarkd and the server
# tests; ccache keeps its objects between runs.
#
#   WAYMARK_TSAN_TESTS   CTest -R regex of the tests to run (default below)
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
build_dir="${WAYMARK_TSAN_BUILD_DIR:-$root/build-tsan}"
jobs="${WAYMARK_JOBS:-2}"
export CCACHE_BASEDIR="$root" CCACHE_NOHASHDIR=1
start=$(date +%s)

default_tests='^(ServerSessionPipeline|ServerTest|ServerProcessTest|ServerWireProcessTest|ServerExport)'
tests="${WAYMARK_TSAN_TESTS:-$default_tests}"

# halt_on_error: the first race fails its test. gRPC's and protobuf's own
# objects are not instrumented (Debian's libraries); the suppressions name
# the reports inside them, never one in our code. Set before the build: the
# build lists each test binary's tests by running it.
export TSAN_OPTIONS="halt_on_error=1:second_deadlock_stack=1:history_size=4:suppressions=$root/scripts/tsan.supp"
cmake -S "$root" -B "$build_dir" -G Ninja -C "$root/cmake/tsan-build.cmake" >/dev/null
cmake --build "$build_dir" -j "$jobs" --target waymark waymarkd waymark_server_tests
built=$(date +%s)

cd "$build_dir"
ctest --output-on-failure -j "$jobs" --timeout 1200 -R "$tests"
ran=$(date +%s)
echo "tsan.sh: ThreadSanitizer tests passed (build $((built - start)) s, tests $((ran - built)) s)" >&2
