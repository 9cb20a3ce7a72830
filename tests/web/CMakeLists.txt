# Browser tests of the web viewer and the HTTP API (tests/web/*.mjs): a real
# waymarkd on 127.0.0.1, maps streamed through the CLI, headless Debian
# chromium driven by playwright-core from the build tree's node_modules.
if(NOT WAYMARK_WEB_MODULES OR NOT TARGET waymarkd)
  return()
endif()
add_test(NAME web.viewer
         COMMAND ${WAYMARK_NODE} ${CMAKE_CURRENT_SOURCE_DIR}/viewer.test.mjs
                 --cli $<TARGET_FILE:waymark> --waymarkd $<TARGET_FILE:waymarkd>
                 --dist ${WAYMARK_WEB_DIST} --modules ${WAYMARK_WEB_MODULES}
                 --las-check ${PROJECT_SOURCE_DIR}/tests/tools/las_check.py
                 --artifacts ${CMAKE_CURRENT_BINARY_DIR}/artifacts)
set_tests_properties(web.viewer PROPERTIES TIMEOUT 420 SKIP_RETURN_CODE 77)
