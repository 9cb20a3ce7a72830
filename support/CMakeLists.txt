# waymark_trials: simulated and cut-out alignment trials (aerial trials from a
# real airborne cloud, synthetic airborne scenes, the simulator's UAV cloud
# against its street map) for the tests and the benchmarks. Not part of
# waymark_core: the service never makes trials, and this is where PCL and the
# simulator meet the aerial code for them.
add_library(waymark_trials STATIC ${CMAKE_CURRENT_SOURCE_DIR}/trials/aerial_trials.cpp)
target_include_directories(waymark_trials PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(waymark_trials PUBLIC waymark_core PRIVATE waymark_warnings waymark_pcl)
