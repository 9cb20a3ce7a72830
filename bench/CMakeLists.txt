# bench: benchmarks that print JSON, each against a peer in the same run.
# Every bench/bench_NAME.cpp is one executable `bench_NAME` that prints one
# JSON object on stdout. Real data is looked up as ../shared/data beside the
# source tree (or $WAYMARK_SHARED_DATA).
file(GLOB WAYMARK_BENCH_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/bench_*.cpp)
# bench_server drives waymarkd, so it needs the server and the client.
if(NOT WAYMARK_BUILD_SERVER)
  list(REMOVE_ITEM WAYMARK_BENCH_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/bench_server.cpp)
endif()
foreach(source ${WAYMARK_BENCH_SOURCES})
  get_filename_component(name ${source} NAME_WE)
  add_executable(${name} ${source})
  target_link_libraries(${name} PRIVATE waymark_core waymark_trials waymark_pcl waymark_warnings
                                        nlohmann_json::nlohmann_json)
  target_compile_definitions(${name} PRIVATE WAYMARK_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  if(name STREQUAL "bench_server")
    target_link_libraries(${name} PRIVATE waymark_server waymark_client)
  endif()
endforeach()
