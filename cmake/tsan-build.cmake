# Initial cache (cmake -C) of the ThreadSanitizer build (build-tsan) that
# scripts/tsan.sh configures: clang with -fsanitize=thread, the server and its
# tests on, the benchmarks and fuzzers off. ThreadSanitizer cannot share a
# build with AddressSanitizer, so this is a build of its own; ccache keeps its
# objects between runs like the other builds'.
set(CMAKE_C_COMPILER clang CACHE STRING "")
set(CMAKE_CXX_COMPILER clang++ CACHE STRING "")
set(CMAKE_BUILD_TYPE RelWithDebInfo CACHE STRING "")
# Line tables are enough for symbolised race reports (both stacks).
set(CMAKE_C_FLAGS_RELWITHDEBINFO "-O1 -gline-tables-only -DNDEBUG" CACHE STRING "")
set(CMAKE_CXX_FLAGS_RELWITHDEBINFO "-O1 -gline-tables-only -DNDEBUG" CACHE STRING "")
set(WAYMARK_SANITIZE "thread" CACHE STRING "")
set(WAYMARK_FUZZ OFF CACHE BOOL "")
set(WAYMARK_BUILD_SERVER ON CACHE BOOL "")
set(WAYMARK_BUILD_TESTS ON CACHE BOOL "")
set(WAYMARK_BUILD_BENCH OFF CACHE BOOL "")
