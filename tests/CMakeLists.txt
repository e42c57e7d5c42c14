# One executable per test_*.cpp (one test file per header family), registered with catch_discover_tests.
find_package(Catch2 2 REQUIRED)
include(Catch)
find_package(OpenCV QUIET COMPONENTS core calib3d)

add_library(conformal_pose_catch_main STATIC catch_main.cpp)
target_link_libraries(conformal_pose_catch_main PUBLIC Catch2::Catch2 conformal_pose conformal_pose_dev_flags)
target_compile_definitions(conformal_pose_catch_main PUBLIC
  CONFORMAL_POSE_SHARED_DATA_DIR="${CMAKE_CURRENT_SOURCE_DIR}/../../shared/data")

file(GLOB CONFORMAL_POSE_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/test_*.cpp)
foreach(src ${CONFORMAL_POSE_TEST_SOURCES})
  get_filename_component(name ${src} NAME_WE)
  add_executable(${name} ${src})
  target_link_libraries(${name} PRIVATE conformal_pose_catch_main)
  # Peers we test against: OpenCV (solvePnP, P3P) and qhull through the baselines target.
  if(OpenCV_FOUND)
    target_link_libraries(${name} PRIVATE ${OpenCV_LIBS})
    target_include_directories(${name} SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
    target_compile_definitions(${name} PRIVATE CONFORMAL_POSE_HAVE_OPENCV=1)
  endif()
  if(TARGET conformal_pose::baselines)
    target_link_libraries(${name} PRIVATE conformal_pose::baselines)
  endif()
  if(TARGET nlohmann_json::nlohmann_json)
    target_link_libraries(${name} PRIVATE nlohmann_json::nlohmann_json)
  endif()
  catch_discover_tests(${name} TEST_PREFIX "${name}:" PROPERTIES TIMEOUT 600)
endforeach()

