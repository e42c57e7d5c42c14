# One Google Benchmark program per bench_*.cpp; run with --benchmark_format=json for scripts.
find_package(benchmark REQUIRED)
find_package(nlohmann_json 3 REQUIRED)  # bench_sampling reads data/lmo_duck_purse_instance.json
file(GLOB CONFORMAL_POSE_BENCH_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/bench_*.cpp)
foreach(src ${CONFORMAL_POSE_BENCH_SOURCES})
  get_filename_component(name ${src} NAME_WE)
  add_executable(${name} ${src})
  target_link_libraries(${name} PRIVATE conformal_pose conformal_pose_dev_flags benchmark::benchmark)
  target_compile_options(${name} PRIVATE -O3)
  conformal_pose_link_peers(${name})
endforeach()
target_link_libraries(bench_sampling PRIVATE nlohmann_json::nlohmann_json)
target_compile_definitions(bench_sampling PRIVATE CONFORMAL_POSE_DATA_DIR="${CONFORMAL_POSE_DATA_DIR}")
