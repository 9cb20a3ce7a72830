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
  list(REMOVE_ITEM WAYMARK_CLI_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/cli/cmd_remote.cpp
       ${CMAKE_CURRENT_SOURCE_DIR}/cli/cmd_align_aerial_remote.cpp)
  set_property(TARGET waymark PROPERTY SOURCES ${WAYMARK_CLI_SOURCES})
endif()

# The Python client (client/python): its message and stub modules are
# generated from the same proto at build time, into the build tree
# (build/client/python/waymark/v1/), by protoc and Debian's grpc_python_plugin.
if(WAYMARK_BUILD_SERVER)
  find_program(WAYMARK_GRPC_PYTHON_PLUGIN grpc_python_plugin)
  if(WAYMARK_GRPC_PYTHON_PLUGIN)
    set(proto_root ${PROJECT_SOURCE_DIR}/proto)
    set(py_out ${CMAKE_CURRENT_BINARY_DIR}/python)
    set(py_stubs ${py_out}/waymark/v1/waymark_pb2.py ${py_out}/waymark/v1/waymark_pb2_grpc.py)
    add_custom_command(
      OUTPUT ${py_stubs}
      COMMAND ${CMAKE_COMMAND} -E make_directory ${py_out}
      COMMAND protobuf::protoc -I ${proto_root} --python_out=${py_out} --grpc_python_out=${py_out}
              --plugin=protoc-gen-grpc_python=${WAYMARK_GRPC_PYTHON_PLUGIN}
              ${proto_root}/waymark/v1/waymark.proto
      DEPENDS ${proto_root}/waymark/v1/waymark.proto
      COMMENT "Generating the Python stubs of waymark.proto"
      VERBATIM)
    add_custom_target(waymark_python_stubs ALL DEPENDS ${py_stubs})
    set(WAYMARK_PYTHON_STUBS_DIR ${py_out} CACHE INTERNAL "generated Python modules")
  else()
    message(STATUS "grpc_python_plugin not found: the Python client's stubs are not generated"
                   " (apt-get install protobuf-compiler-grpc)")
  endif()
endif()
