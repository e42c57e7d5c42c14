# One executable per test_*.cpp (one test file per header family), registered with catch_discover_tests.
find_package(Catch2 2 REQUIRED)
include(Catch)
find_package(nlohmann_json 3 REQUIRED)  # the tests read data/ and the CLI's output

add_library(conformal_pose_catch_main STATIC catch_main.cpp)
target_link_libraries(conformal_pose_catch_main PUBLIC Catch2::Catch2 conformal_pose conformal_pose_dev_flags)
# GCC 12 warns (falsely) inside libstdc++'s <regex>, which catch.hpp includes, at some -O levels.
target_compile_options(conformal_pose_catch_main PRIVATE -Wno-maybe-uninitialized)
target_compile_definitions(conformal_pose_catch_main PUBLIC CONFORMAL_POSE_DATA_DIR="${CONFORMAL_POSE_DATA_DIR}")

# One test program: the Catch2 main, the library (compiled mode when built; HEADER_ONLY: never),
# the evaluation layer, the peers, JSON when found, ctest entries.
function(conformal_pose_add_test name src)
  add_executable(${name} ${src})
  if(NOT "HEADER_ONLY" IN_LIST ARGN)
    target_link_libraries(${name} PRIVATE ${CONFORMAL_POSE_LINK})
  endif()
  target_link_libraries(${name} PRIVATE conformal_pose_catch_main conformal_pose::evaluation)
  conformal_pose_link_peers(${name})
  target_link_libraries(${name} PRIVATE nlohmann_json::nlohmann_json)
  catch_discover_tests(${name} TEST_PREFIX "${name}:" PROPERTIES TIMEOUT 600)
endfunction()

file(GLOB CONFORMAL_POSE_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/test_*.cpp)
foreach(src ${CONFORMAL_POSE_TEST_SOURCES})
  get_filename_component(name ${src} NAME_WE)
  # catch_discover_tests splits or merges ctest entries whose Catch2 name holds '[', ']' or ';'.
  file(STRINGS ${src} bad_names REGEX "TEST_CASE\\(\"[^\"]*[][;]")
  if(bad_names)
    message(FATAL_ERROR "${src}: a test name holds '[', ']' or ';', which ctest registration cannot keep: ${bad_names}")
  endif()
  if(name MATCHES "^test_cli" AND NOT TARGET conformal-pose)
    continue()  # the tool is built with the examples
  endif()
  if(name STREQUAL "test_fast_math")
    continue()  # below: header-only, with its own define
  endif()
  conformal_pose_add_test(${name} ${src})
  if(name MATCHES "^test_cli")
    target_compile_definitions(${name} PRIVATE CONFORMAL_POSE_CLI="$<TARGET_FILE:conformal-pose>")
    add_dependencies(${name} conformal-pose)
  endif()
endforeach()

# The fast-math kernel (CONFORMAL_POSE_FAST_MATH) against the exact ones in one process. Header-only:
# the define changes the headers' inline functions, which the compiled mode of a default build
# holds without it.
conformal_pose_add_test(test_fast_math test_fast_math.cpp HEADER_ONLY)
target_compile_definitions(test_fast_math PRIVATE CONFORMAL_POSE_FAST_MATH=1)

# With AVX the kernels take other code paths (PinholeObjective's single precision in eight float
# lanes, Eigen's four-double packets, FMA contraction): the kernel and refiner tests again, built
# with -march=x86-64-v3, on a host that runs it (the compile-and-run check below).
option(CONFORMAL_POSE_TEST_X86_64_V3 "also build test_ift and test_refine with -march=x86-64-v3 where the host runs it" ON)
if(CONFORMAL_POSE_TEST_X86_64_V3 AND CMAKE_SYSTEM_PROCESSOR MATCHES "^(x86_64|AMD64)$")
  set(v3_probe ${CMAKE_CURRENT_BINARY_DIR}/x86_64_v3_probe.cpp)
  file(WRITE ${v3_probe} "int main() { __builtin_cpu_init(); return __builtin_cpu_supports(\"avx2\") && __builtin_cpu_supports(\"fma\") && __builtin_cpu_supports(\"bmi2\") ? 0 : 1; }\n")
  try_run(v3_runs v3_compiles ${CMAKE_CURRENT_BINARY_DIR}/x86_64_v3_probe_build ${v3_probe}
          COMPILE_DEFINITIONS -march=x86-64-v3)
  if(v3_compiles AND v3_runs EQUAL 0)
    message(STATUS "conformal_pose: test_ift and test_refine also built with -march=x86-64-v3")
    foreach(name test_ift test_refine)
      conformal_pose_add_test(${name}_x86_64_v3 ${name}.cpp HEADER_ONLY)
      target_compile_options(${name}_x86_64_v3 PRIVATE -march=x86-64-v3)
    endforeach()
  else()
    message(STATUS "conformal_pose: this host does not run -march=x86-64-v3 code: no AVX test build")
  endif()
endif()

# Packaging: a consumer project through find_package (installed tree) and through add_subdirectory,
# each built header-only and in the compiled mode, with the same output (tests/consumer).
if(CONFORMAL_POSE_INSTALL)
  add_test(NAME consumer_find_package COMMAND ${CMAKE_COMMAND} -DMODE=find_package
           -DEXPECT_COMPILED=${CONFORMAL_POSE_BUILD_COMPILED}
           -DSOURCE_DIR=${PROJECT_SOURCE_DIR} -DBUILD_DIR=${PROJECT_BINARY_DIR}
           -DCONSUMER_DIR=${CMAKE_CURRENT_SOURCE_DIR}/consumer -DWORK_DIR=${CMAKE_CURRENT_BINARY_DIR}/consumer_fp
           -P ${CMAKE_CURRENT_SOURCE_DIR}/consumer/run_consumer.cmake)
  set_tests_properties(consumer_find_package PROPERTIES TIMEOUT 1200)
endif()
add_test(NAME consumer_add_subdirectory COMMAND ${CMAKE_COMMAND} -DMODE=add_subdirectory -DEXPECT_COMPILED=ON
         -DSOURCE_DIR=${PROJECT_SOURCE_DIR} -DBUILD_DIR=${PROJECT_BINARY_DIR}
         -DCONSUMER_DIR=${CMAKE_CURRENT_SOURCE_DIR}/consumer -DWORK_DIR=${CMAKE_CURRENT_BINARY_DIR}/consumer_as
         -P ${CMAKE_CURRENT_SOURCE_DIR}/consumer/run_consumer.cmake)
set_tests_properties(consumer_add_subdirectory PROPERTIES TIMEOUT 1800)

# ODR: two translation units including every header, linked together.
add_executable(odr_two_translation_units odr/odr_a.cpp odr/odr_b.cpp)
target_link_libraries(odr_two_translation_units PRIVATE conformal_pose conformal_pose_dev_flags)
add_test(NAME odr_two_translation_units COMMAND odr_two_translation_units)
if(TARGET conformal_pose_compiled)
  # The same, with every extern declaration of the compiled mode.
  add_executable(odr_two_translation_units_compiled odr/odr_a.cpp odr/odr_b.cpp)
  target_link_libraries(odr_two_translation_units_compiled PRIVATE conformal_pose::compiled conformal_pose_dev_flags)
  add_test(NAME odr_two_translation_units_compiled COMMAND odr_two_translation_units_compiled)
  # A user's file in the compiled mode leaves every stage of the estimator to the library, and so
  # does one that uses the pieces itself (tests/compiled_mode/direct_calls.cpp).
  set(cp_ns "conformal_pose::")
  set(cp_huber_objective "${cp_ns}PinholeObjective<${cp_ns}HuberLoss>")
  add_library(compiled_mode_user_file OBJECT ${PROJECT_SOURCE_DIR}/bench/compile_cost/one_region.cpp)
  target_link_libraries(compiled_mode_user_file PRIVATE conformal_pose::compiled conformal_pose_dev_flags)
  add_test(NAME compiled_mode_leaves_the_stages_to_the_library
           COMMAND ${CMAKE_COMMAND} -DNM=${CMAKE_NM} -DOBJECT=$<TARGET_OBJECTS:compiled_mode_user_file>
                   "-DNEEDED=PoseEstimator<${cp_huber_objective}, ${cp_ns}BasicEpnpInitializer<double> >::run_stages,${cp_ns}make_pose_region<${cp_ns}Tangent>"
                   -P ${CMAKE_CURRENT_SOURCE_DIR}/compiled_mode/check_extern.cmake)
  add_library(compiled_mode_direct_calls OBJECT compiled_mode/direct_calls.cpp)
  target_link_libraries(compiled_mode_direct_calls PRIVATE conformal_pose::compiled conformal_pose_dev_flags)
  add_test(NAME compiled_mode_leaves_direct_calls_to_the_library
           COMMAND ${CMAKE_COMMAND} -DNM=${CMAKE_NM} -DOBJECT=$<TARGET_OBJECTS:compiled_mode_direct_calls>
                   "-DNEEDED=${cp_ns}detail::epnp_in_frame<double>,${cp_ns}detail::epnp_in_frame<float>,${cp_ns}detail::epnp_object_frame<float>,refine_pose<${cp_huber_objective}, void>,ift_jacobian<${cp_huber_objective}, void>,refine_pose<${cp_ns}PinholeObjective<${cp_ns}CauchyLoss>, void>,PoseEstimator<${cp_ns}PinholeObjective<${cp_ns}QuadraticLoss>, ${cp_ns}BasicEpnpInitializer<double> >::run_stages"
                   -P ${CMAKE_CURRENT_SOURCE_DIR}/compiled_mode/check_extern.cmake)
endif()

# data/ holds the files it was copied with (data/README.md), byte for byte.
add_test(NAME data_sha256 COMMAND ${CMAKE_COMMAND} -DDATA_DIR=${CONFORMAL_POSE_DATA_DIR}
         -P ${CMAKE_CURRENT_SOURCE_DIR}/check_data.cmake)
find_package(Python3 REQUIRED COMPONENTS Interpreter)
add_test(NAME data_examples_reproducible COMMAND ${Python3_EXECUTABLE} ${PROJECT_SOURCE_DIR}/tools/make_cli_examples.py --check)

# The layering of docs/design.md section 7 on the include lines, and no detail:: in applications.
add_test(NAME layering COMMAND bash ${PROJECT_SOURCE_DIR}/tools/check-layers.sh)
# Nothing refers to a folder beside the checkout: a plain clone has only what it holds.
add_test(NAME standalone COMMAND bash ${PROJECT_SOURCE_DIR}/tools/check-standalone.sh)

# bench/report.py --doc, which writes docs/benchmarks.md, on a hand-made result folder.
add_test(NAME bench_report_doc COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/test_bench_report.py)
# The compile-cost programs (bench/compile_cost/, measured by tools/make-benchmarks-doc.sh) still compile.
add_test(NAME compile_cost_programs COMMAND ${Python3_EXECUTABLE} ${PROJECT_SOURCE_DIR}/bench/compile_cost/measure.py
         --syntax-only --cxx ${CMAKE_CXX_COMPILER})
set_tests_properties(compile_cost_programs PROPERTIES TIMEOUT 900)

# The conformal-pose command lines of README.md and docs/*.md, run as written on the files of data/.
if(TARGET conformal-pose)
  add_test(NAME doc_cli COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/run_doc_cli.py
           --repo ${PROJECT_SOURCE_DIR} --cli $<TARGET_FILE:conformal-pose>)
  # The replicas' fitted detector values in replica.hpp are what tools/fit-replica.py gives now
  # (about 3 minutes: some 1000 paper-unit evaluations).
  add_test(NAME replica_fit_reproducible COMMAND ${Python3_EXECUTABLE} ${PROJECT_SOURCE_DIR}/tools/fit-replica.py
           --check --cli $<TARGET_FILE:conformal-pose>)
  set_tests_properties(replica_fit_reproducible PROPERTIES TIMEOUT 1200)
endif()
