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

# `waymarkd --health-check`: the health protocol's client stub lives in the
# executable only (its own library: generated code is not held to our warnings).
add_library(waymarkd_health_probe STATIC ${CMAKE_CURRENT_SOURCE_DIR}/probe/health.proto)
target_link_libraries(waymarkd_health_probe PUBLIC protobuf::libprotobuf gRPC::grpc++)
protobuf_generate(TARGET waymarkd_health_probe LANGUAGE cpp
                  IMPORT_DIRS ${CMAKE_CURRENT_SOURCE_DIR}/probe
                  PROTOC_OUT_DIR ${CMAKE_CURRENT_BINARY_DIR}/probe)
protobuf_generate(TARGET waymarkd_health_probe LANGUAGE grpc
                  GENERATE_EXTENSIONS .grpc.pb.h .grpc.pb.cc
                  PLUGIN "protoc-gen-grpc=$<TARGET_FILE:gRPC::grpc_cpp_plugin>"
                  IMPORT_DIRS ${CMAKE_CURRENT_SOURCE_DIR}/probe
                  PROTOC_OUT_DIR ${CMAKE_CURRENT_BINARY_DIR}/probe)
target_include_directories(waymarkd_health_probe SYSTEM PUBLIC ${CMAKE_CURRENT_BINARY_DIR}/probe
                           ${CMAKE_CURRENT_BINARY_DIR}/probe/probe)
target_sources(waymarkd PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/probe/health_probe.cpp)
target_link_libraries(waymarkd PRIVATE waymarkd_health_probe)
