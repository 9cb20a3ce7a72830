# Fuzz targets for every decoder of outside bytes.
#   WAYMARK_FUZZ=ON (clang): real libFuzzer binaries, run by scripts/fuzz.sh.
#   otherwise: the same targets linked with mutate_main.cpp, run by CTest.
set(WAYMARK_FUZZ_TARGETS kitti nclt pcd ply las trajectory tile cloud_blob signed_link)

add_executable(fuzz_seeds seeds.cpp)
target_link_libraries(fuzz_seeds PRIVATE waymark_cloud)

# The decoders of stored bytes (Draco tiles, keyframe cloud blobs) have their
# own small library; their seeds come from our own encoders.
add_executable(fuzz_store_seeds store_seeds.cpp)
target_link_libraries(fuzz_store_seeds PRIVATE waymark_store_codecs)

# The signed download link check of waymarkd's HTTP side reads requests from
# anyone; its one source file needs OpenSSL only.
add_executable(fuzz_link_seeds link_seeds.cpp)

foreach(name IN LISTS WAYMARK_FUZZ_TARGETS)
  set(seeds fuzz_seeds)
  set(library waymark_cloud)
  if(name STREQUAL "tile" OR name STREQUAL "cloud_blob")
    set(seeds fuzz_store_seeds)
    set(library waymark_store_codecs)
  elseif(name STREQUAL "signed_link")
    set(seeds fuzz_link_seeds)
    set(library OpenSSL::Crypto)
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
                     -P ${CMAKE_CURRENT_SOURCE_DIR}/run_mutation.cmake)
    set_tests_properties(fuzz.${name} PROPERTIES TIMEOUT 300)
  endif()
  target_link_libraries(fuzz_${name} PRIVATE ${library})
  if(name STREQUAL "signed_link")
    target_sources(fuzz_signed_link PRIVATE ${PROJECT_SOURCE_DIR}/server/http/signed_link.cpp)
    target_include_directories(fuzz_signed_link PRIVATE ${PROJECT_SOURCE_DIR}/server)
  endif()
endforeach()
