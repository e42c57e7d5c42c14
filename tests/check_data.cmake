# ctest data_sha256: every file of data/ (data/README.md) has the bytes it was committed with (the copied
# ones: their source's), and no file is missing or unlisted. cmake -DDATA_DIR=<repo>/data -P tests/check_data.cmake
cmake_policy(SET CMP0057 NEW)  # if(IN_LIST)
set(expected
  "lmo_duck_purse_instance.json f3cc13db4c11e421687f421d7a5d9806fcd5435545f9e5849c39eb5c753603d2"
  "semantic_keypoints_3d_mm.json c6733ebe141f95338fe177066e2d3e06fcb03860ea0a123db526fa9c522b9b59"
  "speed_tango_geometry.json e8a25acfbd166c36c62e3bb2c4c60c78ef409dfd2bbfb9154feca631854d0a20"
  "regressions/huber_lm_no_convergence.json 0f428112ffcf66cb2bbefa35dc0432560f12165114586f9fd5a479b4bdf48270"
  # written by tools/make_cli_examples.py (rerunning it gives the same bytes)
  "examples/lmo_duck_calibration.json b431a269f52d59ab98fcc75987c8519ed961752a6f5f5ff1ca26e9736b6f5f20"
  "examples/lmo_duck_pose_calibration.json 20429a514a865c103f584bf311f83c678ed22fea328f45de39f4ae8221ab24cb"
  "examples/lmo_duck_image.json 79af1b35372bc9e1e94dc4397fcf1d432d5d0cf987cc2e2e425fba8164b7f531")
if(NOT DATA_DIR)
  message(FATAL_ERROR "check_data.cmake: pass -DDATA_DIR=<repository>/data")
endif()
set(bad 0)
set(listed "")
foreach(entry IN LISTS expected)
  separate_arguments(parts UNIX_COMMAND "${entry}")
  list(GET parts 0 file)
  list(GET parts 1 sha)
  list(APPEND listed "${file}")
  if(NOT EXISTS "${DATA_DIR}/${file}")
    message(SEND_ERROR "data file missing: ${DATA_DIR}/${file}")
    set(bad 1)
    continue()
  endif()
  file(SHA256 "${DATA_DIR}/${file}" got)
  if(NOT got STREQUAL sha)
    message(SEND_ERROR "${DATA_DIR}/${file}: SHA-256 ${got}, expected ${sha} (data/ holds the source's bytes)")
    set(bad 1)
  endif()
endforeach()
file(GLOB_RECURSE present RELATIVE "${DATA_DIR}" "${DATA_DIR}/*.json")
foreach(file IN LISTS present)
  if(NOT file IN_LIST listed)
    message(SEND_ERROR "${DATA_DIR}/${file}: not pinned in tests/check_data.cmake (add its SHA-256 and a line in data/README.md)")
    set(bad 1)
  endif()
endforeach()
if(bad)
  message(FATAL_ERROR "data/ check failed")
endif()
list(LENGTH listed n)
message(STATUS "data/: ${n} files, SHA-256 as pinned")
