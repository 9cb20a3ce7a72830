# The `waymark` command-line tool: one file per command under cli/.
file(GLOB WAYMARK_CLI_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cli/*.cpp)
add_executable(waymark ${WAYMARK_CLI_SOURCES})
target_link_libraries(waymark PRIVATE waymark_core waymark_warnings nlohmann_json::nlohmann_json)

# libwaymark_client: the C++ client of waymarkd, and the CLI's commands that
# talk to a server (stream, upload, export, watch), when the gRPC API is built.
if(WAYMARK_BUILD_SERVER)
  add_library(waymark_client STATIC ${CMAKE_CURRENT_SOURCE_DIR}/lib/waymark_client.cpp)
  target_include_directories(waymark_client PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/lib)
  target_link_libraries(waymark_client PUBLIC waymark_core waymark_proto gRPC::grpc++
                                       PRIVATE waymark_warnings)
  target_link_libraries(waymark PRIVATE waymark_client)
  target_compile_definitions(waymark PRIVATE WAYMARK_WITH_CLIENT=1)
else()
  list(REMOVE_ITEM WAYMARK_CLI_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/cli/cmd_remote.cpp)
  set_property(TARGET waymark PROPERTY SOURCES ${WAYMARK_CLI_SOURCES})
endif()
