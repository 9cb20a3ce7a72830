# Every dependency comes from Debian 12 packages (scripts/install-deps.sh).
find_package(Threads REQUIRED)
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(nlohmann_json 3.10 REQUIRED)
find_package(SQLite3 REQUIRED)
if(WAYMARK_WITH_POSTGRES)
  find_package(PostgreSQL REQUIRED)  # libpq-dev
endif()
# Ceres: the pose graph's solver (core/graph only; see core/CMakeLists.txt).
find_package(Ceres REQUIRED)
find_package(draco REQUIRED)
find_package(OpenSSL REQUIRED)  # libssl-dev: API key hashing

# PCL: only the components we use, and never VTK (it drags in a GUI stack).
# segmentation: the RANSAC ground-plane peer of bench_segment.
set(CMAKE_DISABLE_FIND_PACKAGE_VTK ON)
find_package(PCL 1.12 REQUIRED COMPONENTS common kdtree search features registration filters io
             sample_consensus segmentation)

# GeographicLib ships only a Find module on Debian.
list(APPEND CMAKE_MODULE_PATH /usr/share/cmake/geographiclib)
find_package(GeographicLib REQUIRED)
add_library(waymark_geographiclib INTERFACE)
target_include_directories(waymark_geographiclib SYSTEM INTERFACE ${GeographicLib_INCLUDE_DIRS})
target_link_libraries(waymark_geographiclib INTERFACE ${GeographicLib_LIBRARIES})

# PCL exports plain library names plus include dirs; wrap them in one target.
add_library(waymark_pcl INTERFACE)
target_include_directories(waymark_pcl SYSTEM INTERFACE ${PCL_INCLUDE_DIRS})
target_link_libraries(waymark_pcl INTERFACE ${PCL_LIBRARIES})
target_compile_definitions(waymark_pcl INTERFACE ${PCL_DEFINITIONS})

if(WAYMARK_BUILD_SERVER)
  find_package(Protobuf REQUIRED)
  find_package(gRPC CONFIG REQUIRED)
  # libcpp-httplib-dev: waymarkd's HTTP side (server/http) and the web viewer.
  find_package(PkgConfig REQUIRED)
  pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)
endif()

if(WAYMARK_BUILD_TESTS)
  find_package(GTest REQUIRED)
endif()
if(WAYMARK_BUILD_BENCH)
  find_package(benchmark REQUIRED)
endif()
