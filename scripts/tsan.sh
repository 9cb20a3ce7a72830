#!/usr/bin/env bash
# Runs waymark's own concurrency under ThreadSanitizer (clang): sessions of
# several maps streaming at once into background map workers that close loops
# and re-tile, the event bus, the SQLite store's writers of one process, the
# PostgreSQL store's listeners, keep-alive and replicas (a throwaway server,
# tests/tools/pg_temp.sh). That is waymark_tsan_tests (tests/CMakeLists.txt),
# which links no gRPC: Debian's gRPC, abseil and protobuf are not built with
# -fsanitize=thread, and TSan reports their internal hand-offs as races in
# the grpcpp header code inlined into our binary (docs/reliability.md).
# ThreadSanitizer cannot share a build with AddressSanitizer, so this is a
# build dir of its own (build-tsan, from cmake/tsan-build.cmake); ccache keeps
# its objects between runs. Every report fails its test (halt_on_error).
#
#   WAYMARK_TSAN_TESTS    CTest -R regex of the tests to run (default: tsan.*)
#   WAYMARK_TSAN_SERVER=1 also build waymarkd and the server tests and run its
#                         concurrent gRPC tests (WAYMARK_TSAN_SERVER_TESTS):
#                         not clean, for the reason above
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
build_dir="${WAYMARK_TSAN_BUILD_DIR:-$root/build-tsan}"
jobs="${WAYMARK_JOBS:-2}"
export CCACHE_BASEDIR="$root" CCACHE_NOHASHDIR=1
start=$(date +%s)

tests="${WAYMARK_TSAN_TESTS:-^tsan\.}"
server_tests='^(ServerSessionPipeline|ServerTest|ServerProcessTest|ServerWireProcessTest|ServerExport)'
targets=(waymark_tsan_tests)
if [ "${WAYMARK_TSAN_SERVER:-0}" = 1 ]; then
  targets+=(waymark waymarkd waymark_server_tests)
  tests="$tests|${WAYMARK_TSAN_SERVER_TESTS:-$server_tests}"
fi

# The suppressions name only libraries that are not instrumented, never a
# waymark function. Set before the build: the build lists each test binary's
# tests by running it.
export TSAN_OPTIONS="halt_on_error=1:second_deadlock_stack=1:history_size=4:suppressions=$root/scripts/tsan.supp"
cmake -S "$root" -B "$build_dir" -G Ninja -C "$root/cmake/tsan-build.cmake" >/dev/null
cmake --build "$build_dir" -j "$jobs" --target "${targets[@]}"
built=$(date +%s)

cd "$build_dir"
ctest --output-on-failure -j "$jobs" --timeout 1200 -R "$tests"
ran=$(date +%s)
echo "tsan.sh: ThreadSanitizer tests passed (build $((built - start)) s, tests $((ran - built)) s)" >&2
