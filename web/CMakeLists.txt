# The web viewer: `npm ci` from the committed package-lock.json into the
# build tree (re-run only when the lock changes), then an esbuild bundle into
# <build>/web/dist, which waymarkd serves (it finds it beside itself).
# Nothing is fetched at run time and nothing generated lands in the sources.
find_program(WAYMARK_NODE node)
find_program(WAYMARK_NPM npm)
if(NOT WAYMARK_NODE OR NOT WAYMARK_NPM)
  message(WARNING "node/npm not found: the web viewer and its browser tests are not built")
  return()
endif()

set(web_build ${CMAKE_CURRENT_BINARY_DIR})
set(web_modules ${web_build}/node_modules)
set(WAYMARK_WEB_MODULES ${web_modules} PARENT_SCOPE)
set(WAYMARK_WEB_DIST ${web_build}/dist PARENT_SCOPE)

add_custom_command(
  OUTPUT ${web_build}/npm-ci.stamp
  COMMAND ${CMAKE_COMMAND} -E copy_if_different ${CMAKE_CURRENT_SOURCE_DIR}/package.json
          ${CMAKE_CURRENT_SOURCE_DIR}/package-lock.json ${web_build}
  COMMAND ${WAYMARK_NPM} ci --no-audit --no-fund --loglevel=error
  COMMAND ${CMAKE_COMMAND} -E touch ${web_build}/npm-ci.stamp
  DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/package.json ${CMAKE_CURRENT_SOURCE_DIR}/package-lock.json
  WORKING_DIRECTORY ${web_build}
  COMMENT "web: npm ci (from package-lock.json)"
  VERBATIM)

file(GLOB web_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*)
add_custom_command(
  OUTPUT ${web_build}/dist/viewer.js ${web_build}/dist/index.html
  COMMAND ${WAYMARK_NODE} ${CMAKE_CURRENT_SOURCE_DIR}/build.mjs --out ${web_build}/dist
          --modules ${web_modules}
  DEPENDS ${web_build}/npm-ci.stamp ${web_sources} ${CMAKE_CURRENT_SOURCE_DIR}/build.mjs
  COMMENT "web: bundling the viewer (esbuild)"
  VERBATIM)

add_custom_target(waymark_web ALL DEPENDS ${web_build}/dist/viewer.js)
