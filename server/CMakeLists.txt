# waymarkd: the gRPC service. The handlers and the server object are a
# library (waymark_server) so that the tests run them in-process.
file(GLOB WAYMARK_SERVER_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp
     ${CMAKE_CURRENT_SOURCE_DIR}/handlers/*.cpp)
list(REMOVE_ITEM WAYMARK_SERVER_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/main.cpp)
add_library(waymark_server STATIC ${WAYMARK_SERVER_SOURCES})
target_include_directories(waymark_server PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(waymark_server PUBLIC waymark_core waymark_proto gRPC::grpc++
                                            gRPC::grpc++_reflection PRIVATE waymark_warnings)

# The HTTP side (REST API and the web viewer's files), over the same context.
file(GLOB WAYMARK_HTTP_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/http/*.cpp)
add_library(waymark_http STATIC ${WAYMARK_HTTP_SOURCES})
target_link_libraries(waymark_http PUBLIC waymark_server PRIVATE PkgConfig::HTTPLIB
                                          nlohmann_json::nlohmann_json OpenSSL::Crypto
                                          waymark_warnings)

add_executable(waymarkd ${CMAKE_CURRENT_SOURCE_DIR}/main.cpp)
target_link_libraries(waymarkd PRIVATE waymark_server waymark_http waymark_warnings)
