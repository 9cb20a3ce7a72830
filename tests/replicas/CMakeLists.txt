# Several waymarkd replicas on one throwaway PostgreSQL (the store tests'
# fixture): failover, a paused owner's fence, WatchMap across replicas. Real
# child processes on 127.0.0.1; label `replicas`, about a minute in all.
if(WAYMARK_WITH_POSTGRES)
  add_executable(waymark_replica_tests test_replicas.cpp ${PROJECT_SOURCE_DIR}/tests/unit/postgres_server.cpp)
  target_include_directories(waymark_replica_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests
                             ${PROJECT_SOURCE_DIR}/tests/server ${PROJECT_SOURCE_DIR}/tests/unit)
  target_link_libraries(waymark_replica_tests PRIVATE waymark_test_support waymark_core waymark_warnings
                        GTest::gtest GTest::gtest_main nlohmann_json::nlohmann_json PostgreSQL::PostgreSQL)
  add_dependencies(waymark_replica_tests waymark waymarkd)
  gtest_discover_tests(waymark_replica_tests DISCOVERY_TIMEOUT 60
                       PROPERTIES TIMEOUT 300 LABELS replicas FIXTURES_REQUIRED postgres
                       ENVIRONMENT WAYMARK_TEST_POSTGRES=${pg_state})
endif()
