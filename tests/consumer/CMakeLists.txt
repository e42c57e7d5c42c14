# A separate project that consumes conformal_pose, either through find_package (installed) or
# through add_subdirectory (CONFORMAL_POSE_SOURCE_DIR set). One program, built twice: header-only,
# and against conformal_pose::compiled when the package has it (run_consumer.cmake compares them).
cmake_minimum_required(VERSION 3.16)
project(conformal_pose_consumer LANGUAGES CXX)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)  # as the installed compiled library was built
endif()
if(CONFORMAL_POSE_SOURCE_DIR)
  add_subdirectory(${CONFORMAL_POSE_SOURCE_DIR} conformal_pose_build)
  if(CONFORMAL_POSE_BUILD_TESTS OR CONFORMAL_POSE_BUILD_EXAMPLES OR CONFORMAL_POSE_BUILD_BENCHMARKS)
    message(FATAL_ERROR "conformal_pose options must default OFF when it is not the top-level project")
  endif()
else()
  find_package(conformal_pose CONFIG REQUIRED)
endif()
add_executable(consumer_header_only main.cpp)
target_link_libraries(consumer_header_only PRIVATE conformal_pose::conformal_pose)
option(CONSUMER_COMPILED "Also build the program against conformal_pose::compiled" ON)
if(CONSUMER_COMPILED AND TARGET conformal_pose::compiled)
  add_executable(consumer_compiled main.cpp)
  target_link_libraries(consumer_compiled PRIVATE conformal_pose::compiled)
endif()
