# Examples and the conformal-pose tool. They use nlohmann-json; the library itself does not.
find_package(nlohmann_json 3 REQUIRED)

file(GLOB CONFORMAL_POSE_CLI_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cli/*.cpp)
add_executable(conformal-pose ${CONFORMAL_POSE_CLI_SOURCES})
target_link_libraries(conformal-pose PRIVATE ${CONFORMAL_POSE_LINK} conformal_pose::evaluation conformal_pose_dev_flags
                      nlohmann_json::nlohmann_json)
if(TARGET conformal_pose::baselines)
  target_link_libraries(conformal-pose PRIVATE conformal_pose::baselines)
  target_compile_definitions(conformal-pose PRIVATE CONFORMAL_POSE_HAVE_BASELINES=1)
endif()

foreach(example calibrate_keypoints custom_objective)
  add_executable(${example} ${example}.cpp)
  target_link_libraries(${example} PRIVATE ${CONFORMAL_POSE_LINK} conformal_pose_dev_flags)
endforeach()
