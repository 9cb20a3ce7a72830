# Tests of waymarkd's HTTP side and the web viewer.
if(NOT TARGET waymark_http)
  return()
endif()
include(GoogleTest)

# The HTTP side's own pieces (signed links, the zip writer), in-process.
add_executable(waymark_http_tests ${CMAKE_CURRENT_SOURCE_DIR}/http_unit_test.cpp)
target_include_directories(waymark_http_tests PRIVATE ${PROJECT_SOURCE_DIR}/server)
target_link_libraries(waymark_http_tests PRIVATE waymark_http waymark_warnings GTest::gtest
                      GTest::gtest_main)
gtest_discover_tests(waymark_http_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 120)

# The viewer and the API in a browser (viewer.test.mjs): a real waymarkd on
# 127.0.0.1, maps streamed through the CLI, headless Debian chromium driven
# by playwright-core from the build tree's node_modules.
if(NOT WAYMARK_WEB_MODULES)
  return()
endif()
add_test(NAME web.viewer
         COMMAND ${WAYMARK_NODE} ${CMAKE_CURRENT_SOURCE_DIR}/viewer.test.mjs
                 --cli $<TARGET_FILE:waymark> --waymarkd $<TARGET_FILE:waymarkd>
                 --dist ${WAYMARK_WEB_DIST} --modules ${WAYMARK_WEB_MODULES}
                 --las-check ${PROJECT_SOURCE_DIR}/tests/tools/las_check.py
                 --artifacts ${CMAKE_CURRENT_BINARY_DIR}/artifacts)
set_tests_properties(web.viewer PROPERTIES TIMEOUT 420 SKIP_RETURN_CODE 77)

# CORS with and without --http-cors-origin: two real waymarkd on 127.0.0.1,
# plain fetch (no browser).
add_test(NAME web.cors
         COMMAND ${WAYMARK_NODE} ${CMAKE_CURRENT_SOURCE_DIR}/cors.test.mjs
                 --cli $<TARGET_FILE:waymark> --waymarkd $<TARGET_FILE:waymarkd>
                 --dist ${WAYMARK_WEB_DIST} --modules ${WAYMARK_WEB_MODULES}
                 --las-check ${PROJECT_SOURCE_DIR}/tests/tools/las_check.py)
set_tests_properties(web.cors PROPERTIES TIMEOUT 120)
