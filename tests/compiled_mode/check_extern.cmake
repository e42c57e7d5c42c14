# ctest driver: in the compiled mode a user's file that calls DeterministicPoseRegion::estimate
# (bench/compile_cost/one_region.cpp, OBJECT) must leave the estimator's stages and the region to
# conformal_pose::compiled: they are undefined there, and nothing under them (EPnP, the LM, the IFT,
# the kernel, the region rules) is defined in it. Fails when a header stops declaring an instance
# extern or an inline body brings a stage back into the user's file.
foreach(v NM OBJECT)
  if(NOT DEFINED ${v})
    message(FATAL_ERROR "check_extern.cmake needs -D${v}=...")
  endif()
endforeach()
execute_process(COMMAND ${NM} -C ${OBJECT} RESULT_VARIABLE rc OUTPUT_VARIABLE symbols ERROR_VARIABLE err)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "${NM} -C ${OBJECT} failed (${rc}): ${err}")
endif()
string(REPLACE "\n" ";" lines "${symbols}")
foreach(needed "PoseEstimator<conformal_pose::PinholeObjective<conformal_pose::HuberLoss>, conformal_pose::BasicEpnpInitializer<double> >::run_stages"
               "conformal_pose::make_pose_region<conformal_pose::Tangent>")
  set(found OFF)
  foreach(line ${lines})
    string(FIND "${line}" "${needed}" at)
    if(NOT at EQUAL -1 AND line MATCHES "^ +U ")
      set(found ON)
    endif()
  endforeach()
  if(NOT found)
    message(FATAL_ERROR "${OBJECT}: '${needed}' is not an undefined symbol: the compiled mode does not hold it")
  endif()
endforeach()
foreach(line ${lines})
  if(line MATCHES "^[0-9a-f]+ [TtWwVv] " AND line MATCHES "run_stages|refine_pose|ift_jacobian|ift_finish|ift_from_linearization|epnp_with_control_points|minkowski_outer|largest_eigenvalue|detail::pose_region<|PinholeObjective<conformal_pose::HuberLoss>::linearize")
    message(FATAL_ERROR "${OBJECT} defines what conformal_pose::compiled holds:\n${line}")
  endif()
endforeach()
message(STATUS "the compiled mode's user file defines no stage of the estimator")
