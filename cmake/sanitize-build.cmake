# Initial cache (cmake -C) of the one sanitizer build CI makes: clang with
# AddressSanitizer and UndefinedBehaviorSanitizer, the server and the tests on,
# the benchmarks off. scripts/test.sh runs a chosen part of its CTest suite
# (scripts/sanitize.sh) and scripts/fuzz.sh builds its libFuzzer targets from
# the same objects, so the two share one configure and one build.
set(CMAKE_C_COMPILER clang CACHE STRING "")
set(CMAKE_CXX_COMPILER clang++ CACHE STRING "")
set(CMAKE_BUILD_TYPE RelWithDebInfo CACHE STRING "")
# Line tables are enough for symbolised sanitizer reports and keep the
# objects and the links of the PCL-heavy binaries small.
set(CMAKE_C_FLAGS_RELWITHDEBINFO "-O2 -gline-tables-only -DNDEBUG" CACHE STRING "")
set(CMAKE_CXX_FLAGS_RELWITHDEBINFO "-O2 -gline-tables-only -DNDEBUG" CACHE STRING "")
set(WAYMARK_SANITIZE "address,undefined" CACHE STRING "")
set(WAYMARK_FUZZ ON CACHE BOOL "")
set(WAYMARK_BUILD_SERVER ON CACHE BOOL "")
set(WAYMARK_BUILD_TESTS ON CACHE BOOL "")
set(WAYMARK_BUILD_BENCH OFF CACHE BOOL "")
