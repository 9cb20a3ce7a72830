# libwaymark_core: algorithms and data. No network or server code here.
#
# waymark_cloud (cloud/, common/ and the pose-file parser) is the small,
# dependency-light part that decodes outside bytes; the fuzz targets link only it.
file(GLOB WAYMARK_CLOUD_SOURCES CONFIGURE_DEPENDS
     ${CMAKE_CURRENT_SOURCE_DIR}/cloud/*.cpp ${CMAKE_CURRENT_SOURCE_DIR}/common/*.cpp)
list(APPEND WAYMARK_CLOUD_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/eval/trajectory.cpp)
add_library(waymark_cloud STATIC ${WAYMARK_CLOUD_SOURCES})
target_include_directories(waymark_cloud PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
# nlohmann_json: the sequence reader looks into a simulated drive's sim.json.
target_link_libraries(waymark_cloud PUBLIC Eigen3::Eigen PRIVATE waymark_warnings
                                           nlohmann_json::nlohmann_json)

# waymark_store_codecs decodes what a store or a tile file holds (Draco tiles,
# keyframe cloud blobs): outside bytes too, kept apart so their fuzz targets
# do not build the whole core.
set(WAYMARK_STORE_CODEC_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/tiles/tile_codec.cpp
    ${CMAKE_CURRENT_SOURCE_DIR}/tiles/point_order.cpp ${CMAKE_CURRENT_SOURCE_DIR}/map/cloud_blob.cpp)
add_library(waymark_store_codecs STATIC ${WAYMARK_STORE_CODEC_SOURCES})
target_link_libraries(waymark_store_codecs PUBLIC waymark_cloud PRIVATE waymark_warnings draco::draco)

file(GLOB_RECURSE WAYMARK_CORE_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
list(REMOVE_ITEM WAYMARK_CORE_SOURCES ${WAYMARK_CLOUD_SOURCES} ${WAYMARK_STORE_CODEC_SOURCES})
if(NOT WAYMARK_WITH_POSTGRES)
  list(REMOVE_ITEM WAYMARK_CORE_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/store/postgres_store.cpp)
endif()
file(GLOB WAYMARK_GRAPH_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/graph/*.cpp)
list(REMOVE_ITEM WAYMARK_CORE_SOURCES ${WAYMARK_GRAPH_SOURCES})
add_library(waymark_graph OBJECT ${WAYMARK_GRAPH_SOURCES})
target_link_libraries(waymark_graph PRIVATE waymark_cloud waymark_warnings Eigen3::Eigen Ceres::ceres)
add_library(waymark_core STATIC ${WAYMARK_CORE_SOURCES} $<TARGET_OBJECTS:waymark_graph>)
target_include_directories(waymark_core PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(waymark_core
  PUBLIC waymark_cloud waymark_store_codecs Eigen3::Eigen Threads::Threads
  PRIVATE waymark_warnings nlohmann_json::nlohmann_json waymark_geographiclib waymark_pcl)
# The pose graph solves with Ceres. Only graph/*.cpp sees Ceres' headers and
# compile flags (an object library folded into core); core links it only.
target_link_libraries(waymark_core PRIVATE $<LINK_ONLY:Ceres::ceres>)
# The map store (SQLite) and the tile codec (Draco) stay private to core.
target_link_libraries(waymark_core PRIVATE SQLite::SQLite3 draco::draco)
if(WAYMARK_WITH_POSTGRES)
  # libpq, for the shared store; the server binaries are only for its tests.
  target_link_libraries(waymark_core PRIVATE PostgreSQL::PostgreSQL)
  set_source_files_properties(store/open_store.cpp PROPERTIES COMPILE_DEFINITIONS WAYMARK_WITH_POSTGRES=1)
endif()
# OpenSSL's libcrypto: API keys (random keys, salted HMAC-SHA-256, constant-time compare).
target_link_libraries(waymark_core PRIVATE OpenSSL::Crypto)
