# Fuzz targets for every decoder of outside bytes.
#   WAYMARK_FUZZ=ON (clang): real libFuzzer binaries, run by scripts/fuzz.sh.
#   otherwise: the same targets linked with mutate_main.cpp, run by CTest.
#
# Each target names the library it fuzzes and the program writing its seeds
# (the seed corpus comes from our own encoders). Inputs that once failed live
# in regressions/NAME/ and are replayed by every run of the target.
set(WAYMARK_FUZZ_CLOUD_TARGETS kitti nclt pcd ply las trajectory imu)
# Cloud-library decoders whose seeds need more than the cloud library.
set(WAYMARK_FUZZ_CLOUD_TARGETS_CORE_SEEDED las_vlrs point_times)
set(WAYMARK_FUZZ_STORE_TARGETS tile cloud_blob)
set(WAYMARK_FUZZ_CORE_TARGETS row_codec tile_key geodetic remote_event)
set(WAYMARK_FUZZ_SERVER_TARGETS scan_message draco_scan)

add_executable(fuzz_seeds seeds.cpp)
target_link_libraries(fuzz_seeds PRIVATE waymark_cloud)

# The decoders of stored bytes (Draco tiles, keyframe cloud blobs) have their
# own small library; their seeds come from our own encoders.
add_executable(fuzz_store_seeds store_seeds.cpp)
target_link_libraries(fuzz_store_seeds PRIVATE waymark_store_codecs)

# The decoders of stored and typed-in values beyond the cloud library (store
# rows, tile keys, geodetic strings), built from their own sources so that
# the fuzz build does not need the whole core (PCL, Ceres).
set(core_dir ${PROJECT_SOURCE_DIR}/core)
# (and the map events replicas send each other: core/mapping/events.cpp)
add_library(waymark_fuzz_values STATIC ${core_dir}/store/row_codec.cpp ${core_dir}/tiles/tile_key.cpp
                                       ${core_dir}/geo/geo_frame.cpp ${core_dir}/mapping/events.cpp)
target_link_libraries(waymark_fuzz_values PUBLIC waymark_cloud PRIVATE waymark_geographiclib
                                                                       waymark_warnings)

# Store rows, tile keys, geodetic strings, LAS CRS records, per-point times.
add_executable(fuzz_core_seeds core_seeds.cpp)
target_link_libraries(fuzz_core_seeds PRIVATE waymark_fuzz_values)

set(WAYMARK_FUZZ_ALL_TARGETS ${WAYMARK_FUZZ_CLOUD_TARGETS} ${WAYMARK_FUZZ_CLOUD_TARGETS_CORE_SEEDED}
                             ${WAYMARK_FUZZ_STORE_TARGETS}
                             ${WAYMARK_FUZZ_CORE_TARGETS})
if(WAYMARK_BUILD_SERVER)
  # What waymarkd unpacks from clients (server/convert.cpp), with the API's
  # messages and the tile codec only, not the whole server.
  add_library(waymark_fuzz_server STATIC ${PROJECT_SOURCE_DIR}/server/convert.cpp)
  target_include_directories(waymark_fuzz_server PUBLIC ${PROJECT_SOURCE_DIR}/server)
  target_link_libraries(waymark_fuzz_server PUBLIC waymark_fuzz_values waymark_store_codecs
                                                   waymark_proto PRIVATE waymark_warnings)
  add_executable(fuzz_server_seeds server_seeds.cpp)
  target_link_libraries(fuzz_server_seeds PRIVATE waymark_fuzz_server)
  # The signed download link check of waymarkd's HTTP side reads requests
  # from anyone; its one source file needs OpenSSL only.
  add_library(waymark_fuzz_link STATIC ${PROJECT_SOURCE_DIR}/server/http/signed_link.cpp)
  target_include_directories(waymark_fuzz_link PUBLIC ${PROJECT_SOURCE_DIR}/server)
  target_link_libraries(waymark_fuzz_link PUBLIC OpenSSL::Crypto PRIVATE waymark_warnings)
  add_executable(fuzz_link_seeds link_seeds.cpp)
  list(APPEND WAYMARK_FUZZ_ALL_TARGETS ${WAYMARK_FUZZ_SERVER_TARGETS} signed_link)
endif()

# The target list, for scripts/fuzz.sh (one name a line).
string(REPLACE ";" "\n" fuzz_target_lines "${WAYMARK_FUZZ_ALL_TARGETS}")
file(WRITE ${CMAKE_CURRENT_BINARY_DIR}/targets.txt "${fuzz_target_lines}\n")

# Mutants per CTest run; the targets that decode Draco streams are ~100x
# slower per input, so they get fewer (libFuzzer goes deeper in fuzz.sh).
set(WAYMARK_FUZZ_SLOW_TARGETS draco_scan scan_message)

function(waymark_fuzz_target name library seeds)
  set(iterations 20000)
  if(name IN_LIST WAYMARK_FUZZ_SLOW_TARGETS)
    set(iterations 4000)
  endif()
  if(WAYMARK_FUZZ)
    add_executable(fuzz_${name} fuzz_${name}.cpp)
    target_compile_options(fuzz_${name} PRIVATE -fsanitize=fuzzer)
    target_link_options(fuzz_${name} PRIVATE -fsanitize=fuzzer)
  else()
    add_executable(fuzz_${name} fuzz_${name}.cpp mutate_main.cpp)
    add_test(NAME fuzz.${name}
             COMMAND ${CMAKE_COMMAND} -DSEEDS=$<TARGET_FILE:${seeds}> -DTARGET=$<TARGET_FILE:fuzz_${name}>
                     -DCORPUS=${CMAKE_CURRENT_BINARY_DIR}/seeds -DNAME=${name}
                     -DREGRESSIONS=${CMAKE_CURRENT_SOURCE_DIR}/regressions/${name}
                     -DITERATIONS=${iterations}
                     -P ${CMAKE_CURRENT_SOURCE_DIR}/run_mutation.cmake)
    set_tests_properties(fuzz.${name} PROPERTIES TIMEOUT 300 LABELS fuzz)
  endif()
  target_link_libraries(fuzz_${name} PRIVATE ${library})
endfunction()

foreach(name IN LISTS WAYMARK_FUZZ_CLOUD_TARGETS)
  waymark_fuzz_target(${name} waymark_cloud fuzz_seeds)
endforeach()
foreach(name IN LISTS WAYMARK_FUZZ_CLOUD_TARGETS_CORE_SEEDED)
  waymark_fuzz_target(${name} waymark_cloud fuzz_core_seeds)
endforeach()
foreach(name IN LISTS WAYMARK_FUZZ_STORE_TARGETS)
  waymark_fuzz_target(${name} waymark_store_codecs fuzz_store_seeds)
endforeach()
foreach(name IN LISTS WAYMARK_FUZZ_CORE_TARGETS)
  waymark_fuzz_target(${name} waymark_fuzz_values fuzz_core_seeds)
endforeach()
if(WAYMARK_BUILD_SERVER)
  foreach(name IN LISTS WAYMARK_FUZZ_SERVER_TARGETS)
    waymark_fuzz_target(${name} waymark_fuzz_server fuzz_server_seeds)
  endforeach()
  waymark_fuzz_target(signed_link waymark_fuzz_link fuzz_link_seeds)
endif()
