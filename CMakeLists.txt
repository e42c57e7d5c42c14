cmake_minimum_required(VERSION 3.16)
# The version is written once, in core/version.hpp; the package version and conformal-pose --version
# both come from there.
file(STRINGS ${CMAKE_CURRENT_SOURCE_DIR}/include/conformal_pose/core/version.hpp cp_version_lines
     REGEX "^#define CONFORMAL_POSE_VERSION_(MAJOR|MINOR|PATCH) [0-9]+$")
foreach(part MAJOR MINOR PATCH)
  string(REGEX MATCH "CONFORMAL_POSE_VERSION_${part} ([0-9]+)" _ "${cp_version_lines}")
  set(cp_version_${part} ${CMAKE_MATCH_1})
endforeach()
project(conformal_pose VERSION ${cp_version_MAJOR}.${cp_version_MINOR}.${cp_version_PATCH} LANGUAGES CXX
        DESCRIPTION "Deterministic 6D pose confidence regions with conformal coverage")

set(CONFORMAL_POSE_IS_TOP_LEVEL OFF)
if(CMAKE_CURRENT_SOURCE_DIR STREQUAL CMAKE_SOURCE_DIR)
  set(CONFORMAL_POSE_IS_TOP_LEVEL ON)
endif()

option(CONFORMAL_POSE_BUILD_TESTS "Build the Catch2 tests" ${CONFORMAL_POSE_IS_TOP_LEVEL})
option(CONFORMAL_POSE_BUILD_BENCHMARKS "Build the Google Benchmark programs" ${CONFORMAL_POSE_IS_TOP_LEVEL})
option(CONFORMAL_POSE_BUILD_EXAMPLES "Build the examples and the conformal-pose tool" ${CONFORMAL_POSE_IS_TOP_LEVEL})
option(CONFORMAL_POSE_INSTALL "Generate the install target" ${CONFORMAL_POSE_IS_TOP_LEVEL})
option(CONFORMAL_POSE_BUILD_COMPILED "Build conformal_pose::compiled, the default instantiations compiled once" ON)
option(CONFORMAL_POSE_FAST_MATH "Also compile the per-keypoint kernel for AVX2 with FMA, chosen at run time: faster, not bit-reproducible across CPUs (core/kernel_isa.hpp)" OFF)
option(CONFORMAL_POSE_SANITIZE "Build tests and tools with AddressSanitizer + UBSan" OFF)
option(CONFORMAL_POSE_SANITIZE_THREAD "Build tests and tools with ThreadSanitizer" OFF)
# The Python module (python/: pybind11 + numpy) defaults ON when this is the top-level project and
# both are found; consumers that add_subdirectory() or find_package() this library never look for Python.
set(CONFORMAL_POSE_PYTHON_DEPS_FOUND OFF)
if(CONFORMAL_POSE_IS_TOP_LEVEL)
  include(${CMAKE_CURRENT_SOURCE_DIR}/python/conformal_pose_python.cmake)
endif()
option(CONFORMAL_POSE_BUILD_PYTHON "Build the Python module conformal_pose (pybind11, numpy)" ${CONFORMAL_POSE_PYTHON_DEPS_FOUND})

include(GNUInstallDirs)

if(NOT TARGET Eigen3::Eigen)
  find_package(Eigen3 3.4 REQUIRED NO_MODULE)
endif()

# The library: header-only, Eigen alone.
add_library(conformal_pose INTERFACE)
add_library(conformal_pose::conformal_pose ALIAS conformal_pose)
target_compile_features(conformal_pose INTERFACE cxx_std_17)
target_include_directories(conformal_pose INTERFACE
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(conformal_pose INTERFACE Eigen3::Eigen)
# Every translation unit that includes the headers must agree on it (the kernel's inline functions
# differ), so it travels with the target, to the compiled mode and to installed consumers.
if(CONFORMAL_POSE_FAST_MATH)
  target_compile_definitions(conformal_pose INTERFACE CONFORMAL_POSE_FAST_MATH=1)
endif()

# Project-internal flags for our own programs only; nothing here reaches consumers.
add_library(conformal_pose_dev_flags INTERFACE)
target_compile_options(conformal_pose_dev_flags INTERFACE -Wall -Wextra -Wpedantic -Werror)
if(CONFORMAL_POSE_SANITIZE)
  target_compile_options(conformal_pose_dev_flags INTERFACE
    -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer)
  target_link_options(conformal_pose_dev_flags INTERFACE -fsanitize=address,undefined)
endif()
if(CONFORMAL_POSE_SANITIZE_THREAD)
  target_compile_options(conformal_pose_dev_flags INTERFACE -fsanitize=thread -fno-omit-frame-pointer)
  target_link_options(conformal_pose_dev_flags INTERFACE -fsanitize=thread)
endif()

# The compiled mode (core/common.hpp): the same headers, with the default instantiations compiled
# once into a static library. Linking it defines CONFORMAL_POSE_COMPILED, under which the headers
# declare those instantiations extern. src/ itself is compiled without that define: it instantiates
# what it calls as a header-only file would, except that the three estimator objects share EPnP from
# src/pnp.cpp (see src/pinhole_estimator.cpp). src/pinhole_estimator.cpp is compiled once per built-in
# loss, read from the one list of them (objective/losses.hpp), one object each, so cores share them.
if(CONFORMAL_POSE_BUILD_COMPILED)
  file(STRINGS ${CMAKE_CURRENT_SOURCE_DIR}/include/conformal_pose/objective/losses.hpp cp_loss_line
       REGEX "^#define CONFORMAL_POSE_FOR_EACH_BUILTIN_LOSS_WITH\\(M, prefix\\) ")
  string(REGEX MATCHALL "M\\(prefix, [A-Za-z0-9_]+\\)" cp_losses "${cp_loss_line}")
  if(NOT cp_losses)
    message(FATAL_ERROR "include/conformal_pose/objective/losses.hpp: no one-line "
                        "'#define CONFORMAL_POSE_FOR_EACH_BUILTIN_LOSS_WITH(M, prefix) M(prefix, ...) ...' to read the built-in losses from")
  endif()
  set(cp_compiled_sources src/ift.cpp src/propagation.cpp src/calibration.cpp src/pnp.cpp src/pnp_float.cpp)
  foreach(x ${cp_losses})
    string(REGEX REPLACE "M\\(prefix, ([A-Za-z0-9_]+)\\)" "\\1" loss "${x}")
    set(cp_loss_source ${CMAKE_CURRENT_BINARY_DIR}/compiled/pinhole_estimator_${loss}.cpp)
    # Written through configure_file, which leaves an unchanged file (and its object) alone.
    file(WRITE ${cp_loss_source}.in
         "#define CONFORMAL_POSE_COMPILED_LOSS ${loss}\n#include \"${CMAKE_CURRENT_SOURCE_DIR}/src/pinhole_estimator.cpp\"\n")
    configure_file(${cp_loss_source}.in ${cp_loss_source} COPYONLY)
    list(APPEND cp_compiled_sources ${cp_loss_source})
  endforeach()
  add_library(conformal_pose_compiled STATIC ${cp_compiled_sources})
  add_library(conformal_pose::compiled ALIAS conformal_pose_compiled)
  target_link_libraries(conformal_pose_compiled PUBLIC conformal_pose)
  target_compile_definitions(conformal_pose_compiled INTERFACE CONFORMAL_POSE_COMPILED=1)
  # PIC: it links into shared objects too (the Python module). Hidden: its instances stay inside
  # the program or library that links it, as a header-only user's would.
  set_target_properties(conformal_pose_compiled PROPERTIES EXPORT_NAME compiled POSITION_INDEPENDENT_CODE ON
                        CXX_VISIBILITY_PRESET hidden VISIBILITY_INLINES_HIDDEN ON)
  if(CONFORMAL_POSE_IS_TOP_LEVEL)
    target_link_libraries(conformal_pose_compiled PRIVATE $<BUILD_INTERFACE:conformal_pose_dev_flags>)
  elseif(NOT CONFORMAL_POSE_INSTALL)
    # Under add_subdirectory it is built only as the dependency of a target that links it: a
    # project that uses the headers alone does not wait for it.
    set_target_properties(conformal_pose_compiled PROPERTIES EXCLUDE_FROM_ALL ON)
  endif()
endif()
# What this project's own programs link: the compiled mode when it is built (the benchmarks only in
# a Release tree, bench/CMakeLists.txt). The -march=x86-64-v3 tests stay header-only: their point is
# the code their own flags generate.
if(TARGET conformal_pose_compiled)
  set(CONFORMAL_POSE_LINK conformal_pose::compiled)
else()
  set(CONFORMAL_POSE_LINK conformal_pose::conformal_pose)
endif()

if(CONFORMAL_POSE_INSTALL)
  include(CMakePackageConfigHelpers)
  # The core alone: Eigen is its only dependency. The baselines (qhull) and the evaluation replicas
  # are components of this repository's applications, not of the installed library.
  install(DIRECTORY include/ DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}
          PATTERN "baselines" EXCLUDE PATTERN "evaluation" EXCLUDE)
  install(TARGETS conformal_pose EXPORT conformal_poseTargets)
  if(TARGET conformal_pose_compiled)
    install(TARGETS conformal_pose_compiled EXPORT conformal_poseTargets ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR})
  endif()
  set(CONFORMAL_POSE_CMAKE_DIR ${CMAKE_INSTALL_DATADIR}/cmake/conformal_pose)
  install(EXPORT conformal_poseTargets NAMESPACE conformal_pose::
          DESTINATION ${CONFORMAL_POSE_CMAKE_DIR})
  configure_package_config_file(cmake/conformal_poseConfig.cmake.in
    ${CMAKE_CURRENT_BINARY_DIR}/conformal_poseConfig.cmake
    INSTALL_DESTINATION ${CONFORMAL_POSE_CMAKE_DIR})
  write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/conformal_poseConfigVersion.cmake
    COMPATIBILITY SameMajorVersion ARCH_INDEPENDENT)
  install(FILES ${CMAKE_CURRENT_BINARY_DIR}/conformal_poseConfig.cmake
                ${CMAKE_CURRENT_BINARY_DIR}/conformal_poseConfigVersion.cmake
          DESTINATION ${CONFORMAL_POSE_CMAKE_DIR})
endif()

# Sampling baselines need qhull; they are kept out of the core include graph.
find_package(Qhull CONFIG QUIET)
if(Qhull_FOUND)
  add_library(conformal_pose_baselines INTERFACE)
  add_library(conformal_pose::baselines ALIAS conformal_pose_baselines)
  target_link_libraries(conformal_pose_baselines INTERFACE conformal_pose Qhull::qhull_r)
endif()

# The repository's real data (data/README.md names the sources), read by the tests and benchmarks.
set(CONFORMAL_POSE_DATA_DIR ${CMAKE_CURRENT_SOURCE_DIR}/data)

# The seeded LM-O / SPEED replicas (simulated detector on real geometry): the evaluation's component.
add_library(conformal_pose_evaluation INTERFACE)
add_library(conformal_pose::evaluation ALIAS conformal_pose_evaluation)
target_link_libraries(conformal_pose_evaluation INTERFACE conformal_pose)

# The peers that tests and benchmarks compare against: OpenCV (solvePnP, P3P) when installed, and
# qhull through the baselines target.
if(CONFORMAL_POSE_BUILD_TESTS OR CONFORMAL_POSE_BUILD_BENCHMARKS)
  find_package(OpenCV QUIET COMPONENTS core calib3d)
endif()
function(conformal_pose_link_peers target)
  if(OpenCV_FOUND)
    target_link_libraries(${target} PRIVATE ${OpenCV_LIBS})
    target_include_directories(${target} SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
    target_compile_definitions(${target} PRIVATE CONFORMAL_POSE_HAVE_OPENCV=1)
  endif()
  if(TARGET conformal_pose::baselines)
    target_link_libraries(${target} PRIVATE conformal_pose::baselines)
  endif()
endfunction()

if(CONFORMAL_POSE_BUILD_EXAMPLES)
  add_subdirectory(examples)
endif()
if(CONFORMAL_POSE_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(CONFORMAL_POSE_BUILD_BENCHMARKS)
  add_subdirectory(bench)
endif()
if(CONFORMAL_POSE_BUILD_PYTHON)
  add_subdirectory(python)
endif()
