# Reliability tests: waymarkd as a child process on a real SQLite store,
# killed, filled and made read-only (test_crash_recovery.cpp). Bounded in time
# and count; the counts go to reliability-summary.txt, which scripts/test.sh
# prints.
add_executable(waymark_reliability_tests test_crash_recovery.cpp test_load.cpp)
target_include_directories(waymark_reliability_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests
                           ${PROJECT_SOURCE_DIR}/tests/server)
target_link_libraries(waymark_reliability_tests PRIVATE waymark_test_support waymark_client waymark_core waymark_warnings
                      GTest::gtest GTest::gtest_main)
add_dependencies(waymark_reliability_tests waymark waymarkd)
set(WAYMARK_RELIABILITY_SUMMARY ${CMAKE_BINARY_DIR}/reliability-summary.txt)
gtest_discover_tests(waymark_reliability_tests DISCOVERY_TIMEOUT 60 TEST_FILTER "-PostgresFaults*"
                     PROPERTIES TIMEOUT 600 LABELS reliability
                     ENVIRONMENT WAYMARK_RELIABILITY_SUMMARY=${WAYMARK_RELIABILITY_SUMMARY})
# The same faults on PostgreSQL, on the suite's throwaway server (the
# `postgres` fixture of tests/CMakeLists.txt).
if(WAYMARK_WITH_POSTGRES)
  target_sources(waymark_reliability_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests/unit/postgres_server.cpp)
  target_include_directories(waymark_reliability_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests/unit)
  target_link_libraries(waymark_reliability_tests PRIVATE PostgreSQL::PostgreSQL)
  target_compile_definitions(waymark_reliability_tests PRIVATE WAYMARK_TEST_WITH_POSTGRES)
  gtest_discover_tests(waymark_reliability_tests DISCOVERY_TIMEOUT 60 TEST_FILTER "PostgresFaults*"
                       PROPERTIES TIMEOUT 600 LABELS reliability FIXTURES_REQUIRED postgres
                       ENVIRONMENT "WAYMARK_RELIABILITY_SUMMARY=${WAYMARK_RELIABILITY_SUMMARY};WAYMARK_TEST_POSTGRES=${CMAKE_BINARY_DIR}/tests/postgres-server")
endif()

# Security checks over the whole API (label security): tenant isolation on
# every RPC and HTTP route, and no key or token in any log.
add_executable(waymark_security_tests test_tenant_isolation.cpp test_secrets_in_logs.cpp)
target_include_directories(waymark_security_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests
                           ${PROJECT_SOURCE_DIR}/tests/server)
target_link_libraries(waymark_security_tests PRIVATE waymark_test_support waymark_http waymark_client
                      waymark_core waymark_warnings PkgConfig::HTTPLIB nlohmann_json::nlohmann_json
                      GTest::gtest GTest::gtest_main)
add_dependencies(waymark_security_tests waymark waymarkd)
gtest_discover_tests(waymark_security_tests DISCOVERY_TIMEOUT 60
                     PROPERTIES TIMEOUT 300 LABELS security)
