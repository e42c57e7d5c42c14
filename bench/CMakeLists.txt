# One Google Benchmark program per bench_*.cpp; run with --benchmark_format=json for scripts.
find_package(benchmark REQUIRED)
find_package(nlohmann_json 3 REQUIRED)  # bench_sampling reads data/lmo_duck_purse_instance.json
file(GLOB CONFORMAL_POSE_BENCH_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/bench_*.cpp)
# Every benchmark is built -O3. In a Release tree they link the compiled mode, which is built -O3
# too and holds the same code (tests/consumer checks the bits); in any other tree its objects would
# not be optimised like the benchmark, so they stay header-only.
set(cp_bench_link conformal_pose)
if(CMAKE_BUILD_TYPE STREQUAL "Release")
  set(cp_bench_link ${CONFORMAL_POSE_LINK})
endif()
function(conformal_pose_add_bench name src link)
  add_executable(${name} ${src})
  target_link_libraries(${name} PRIVATE ${link} conformal_pose_dev_flags benchmark::benchmark)
  target_compile_options(${name} PRIVATE -O3)
  conformal_pose_link_peers(${name})
endfunction()
foreach(src ${CONFORMAL_POSE_BENCH_SOURCES})
  get_filename_component(name ${src} NAME_WE)
  conformal_pose_add_bench(${name} ${src} ${cp_bench_link})
endforeach()
# The region with the opt-in fast-math kernel (CONFORMAL_POSE_FAST_MATH) beside the exact one, in one
# run: bench_region again, header-only, since the define changes the headers' inline functions.
conformal_pose_add_bench(bench_region_fast_math ${CMAKE_CURRENT_SOURCE_DIR}/bench_region.cpp conformal_pose)
target_compile_definitions(bench_region_fast_math PRIVATE CONFORMAL_POSE_FAST_MATH=1)
target_link_libraries(bench_sampling PRIVATE nlohmann_json::nlohmann_json)
target_compile_definitions(bench_sampling PRIVATE CONFORMAL_POSE_DATA_DIR="${CONFORMAL_POSE_DATA_DIR}")
