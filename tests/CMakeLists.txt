# Unit and integration tests: one gtest binary from tests/unit/*.cpp, each
# test registered with CTest. Tests that need ../shared/data skip when absent.
include(GoogleTest)

# The build's absolute paths (sources, CLI, server) reach the tests through
# one small library (see test_support.hpp): on every test's command line they
# would make each test object differ between clones and defeat ccache.
add_library(waymark_test_support STATIC ${CMAKE_CURRENT_SOURCE_DIR}/unit/test_support.cpp)
target_include_directories(waymark_test_support PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(waymark_test_support PUBLIC GTest::gtest PRIVATE waymark_warnings)
target_compile_definitions(waymark_test_support PRIVATE
  WAYMARK_TEST_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
  WAYMARK_TEST_CLI_PATH="$<TARGET_FILE:waymark>")
if(WAYMARK_BUILD_SERVER)
  target_compile_definitions(waymark_test_support PRIVATE
    WAYMARK_TEST_WAYMARKD_PATH="$<TARGET_FILE:waymarkd>")
endif()

file(GLOB WAYMARK_UNIT_TESTS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/unit/*.cpp)
list(FILTER WAYMARK_UNIT_TESTS EXCLUDE REGEX "/test_support\\.cpp$")
add_executable(waymark_tests ${WAYMARK_UNIT_TESTS})
target_include_directories(waymark_tests PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(waymark_tests PRIVATE waymark_test_support waymark_core waymark_trials waymark_pcl waymark_warnings GTest::gtest GTest::gtest_main
                                            nlohmann_json::nlohmann_json)
add_dependencies(waymark_tests waymark)
if(WAYMARK_WITH_POSTGRES)
  target_link_libraries(waymark_tests PRIVATE PostgreSQL::PostgreSQL)
else()
  list(FILTER WAYMARK_UNIT_TESTS EXCLUDE REGEX "(postgres_server|test_map_store_postgres)\\.cpp$")
  set_property(TARGET waymark_tests PROPERTY SOURCES ${WAYMARK_UNIT_TESTS})
endif()
gtest_discover_tests(waymark_tests DISCOVERY_TIMEOUT 60 TEST_FILTER "-Postgres*"
                     PROPERTIES TIMEOUT 300)

# The PostgreSQL store tests share one throwaway server, started and stopped
# around them by a CTest fixture (tests/tools/pg_temp.sh; Unix socket only).
if(WAYMARK_WITH_POSTGRES)
  set(pg_state ${CMAKE_CURRENT_BINARY_DIR}/postgres-server)
  add_test(NAME postgres.start COMMAND sh ${CMAKE_CURRENT_SOURCE_DIR}/tools/pg_temp.sh start ${pg_state})
  add_test(NAME postgres.stop COMMAND sh ${CMAKE_CURRENT_SOURCE_DIR}/tools/pg_temp.sh stop ${pg_state})
  set_tests_properties(postgres.start PROPERTIES FIXTURES_SETUP postgres TIMEOUT 120)
  set_tests_properties(postgres.stop PROPERTIES FIXTURES_CLEANUP postgres TIMEOUT 120)
  gtest_discover_tests(waymark_tests DISCOVERY_TIMEOUT 60 TEST_FILTER "Postgres*"
                       PROPERTIES TIMEOUT 300 FIXTURES_REQUIRED postgres
                       ENVIRONMENT WAYMARK_TEST_POSTGRES=${pg_state})
endif()

# ThreadSanitizer's test binary (scripts/tsan.sh): the unit tests whose code
# runs threads of waymark's own (map workers and their re-tiling, the store's
# writers, listeners and keep-alive, the replicas' follower) and nothing that
# links gRPC, whose Debian build TSan cannot see into. Of their files' tests
# it runs those with threads (the filter below); the single-threaded
# contract tests come along so that the PostgreSQL instantiation has its
# tests. Only in a -fsanitize=thread build; its tests are named tsan.*.
if(WAYMARK_SANITIZE MATCHES "thread")
  set(tsan_sources test_concurrent_mapping test_store_writers_and_drain test_map_store
                   test_map_store_tenants test_mapping)
  if(WAYMARK_WITH_POSTGRES)
    list(APPEND tsan_sources test_map_store_postgres postgres_server)
  endif()
  list(TRANSFORM tsan_sources PREPEND ${CMAKE_CURRENT_SOURCE_DIR}/unit/)
  list(TRANSFORM tsan_sources APPEND .cpp)
  add_executable(waymark_tsan_tests ${tsan_sources})
  target_include_directories(waymark_tsan_tests PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
  target_link_libraries(waymark_tsan_tests PRIVATE waymark_test_support waymark_core waymark_trials
                        waymark_pcl waymark_warnings GTest::gtest GTest::gtest_main
                        nlohmann_json::nlohmann_json)
  if(WAYMARK_WITH_POSTGRES)
    target_link_libraries(waymark_tsan_tests PRIVATE PostgreSQL::PostgreSQL)
    gtest_discover_tests(waymark_tsan_tests DISCOVERY_TIMEOUT 120 TEST_PREFIX "tsan."
                         TEST_FILTER "Postgres*" PROPERTIES TIMEOUT 900 FIXTURES_REQUIRED postgres
                         ENVIRONMENT WAYMARK_TEST_POSTGRES=${pg_state})
  endif()
  gtest_discover_tests(waymark_tsan_tests DISCOVERY_TIMEOUT 120 TEST_PREFIX "tsan."
                       TEST_FILTER "*ConcurrentMapping*:EventBus.*:StoreWriters.*:MapWorkDrain.*:StoreFiles.Processes*-Postgres*"
                       PROPERTIES TIMEOUT 900)
endif()

# The container image, compose file and Kubernetes manifests (deploy/).
if(WAYMARK_BUILD_SERVER)
  add_subdirectory(deploy)
endif()

# waymarkd end to end (tests/server/*.cpp): a real server on 127.0.0.1 with a
# free port, in-process or as a child process, and the C++ client.
if(WAYMARK_BUILD_SERVER)
  file(GLOB WAYMARK_SERVER_TESTS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/server/*.cpp)
  add_executable(waymark_server_tests ${WAYMARK_SERVER_TESTS})
  target_include_directories(waymark_server_tests PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}
                             ${CMAKE_CURRENT_SOURCE_DIR}/server)
  target_link_libraries(waymark_server_tests PRIVATE waymark_test_support waymark_server waymark_client waymark_core waymark_trials
                        waymark_warnings GTest::gtest GTest::gtest_main nlohmann_json::nlohmann_json)
  add_dependencies(waymark_server_tests waymark waymarkd)
  # The health-checking protocol's client stub: the one `waymarkd
  # --health-check` uses (server/probe), not a second copy.
  target_link_libraries(waymark_server_tests PRIVATE waymarkd_health_probe)
  gtest_discover_tests(waymark_server_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 300)
  # The crash-recovery matrix (tests/reliability).
  add_subdirectory(reliability)
  # Replicas on one PostgreSQL (tests/replicas).
  add_subdirectory(replicas)
endif()

# The Python client (client/python) against a real waymarkd: the same scans as
# the C++ client, the same poses. Runs with Debian's interpreter, which sees
# python3-grpcio.
if(WAYMARK_BUILD_SERVER AND TARGET waymark_python_stubs)
  add_test(NAME server.python_client_same_poses_as_cpp
           COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/server/test_python_client.py
                   $<TARGET_FILE:waymark> $<TARGET_FILE:waymarkd>
                   ${PROJECT_SOURCE_DIR}/client/python ${WAYMARK_PYTHON_STUBS_DIR}
                   ${CMAKE_CURRENT_BINARY_DIR}/python-client)
  set_tests_properties(server.python_client_same_poses_as_cpp PROPERTIES TIMEOUT 600)
endif()
