# Finds what the Python module needs (a Python 3 interpreter with its development headers, numpy,
# pybind11) and sets CONFORMAL_POSE_PYTHON_DEPS_FOUND. Included by the top-level CMakeLists.txt only
# when this is the top-level project, so that consumers never search for Python.
#
# The first interpreter CMake finds may lack numpy (a pyenv or virtualenv shim ahead of Debian's on
# PATH). Unless the user named one (-DPython3_EXECUTABLE=...), Debian's /usr/bin/python3 is then
# tried, with FindPython's cached results cleared so that its headers match it.
set(CONFORMAL_POSE_PYTHON_DEPS_FOUND OFF)
set(_cp_user_python "${Python3_EXECUTABLE}")

function(_cp_python_has_numpy out)
  set(${out} OFF PARENT_SCOPE)
  if(Python3_FOUND)
    execute_process(COMMAND "${Python3_EXECUTABLE}" -c "import numpy"
                    RESULT_VARIABLE rc OUTPUT_QUIET ERROR_QUIET)
    if(rc EQUAL 0)
      set(${out} ON PARENT_SCOPE)
    endif()
  endif()
endfunction()

find_package(Python3 3.7 QUIET COMPONENTS Interpreter Development.Module)
_cp_python_has_numpy(_cp_numpy)
if(NOT _cp_numpy AND NOT _cp_user_python AND EXISTS /usr/bin/python3
   AND NOT "${Python3_EXECUTABLE}" STREQUAL "/usr/bin/python3")
  get_cmake_property(_cp_cache CACHE_VARIABLES)
  foreach(v ${_cp_cache})
    if(v MATCHES "^_Python3_")
      unset(${v} CACHE)
    endif()
  endforeach()
  set(Python3_EXECUTABLE /usr/bin/python3)
  find_package(Python3 3.7 QUIET COMPONENTS Interpreter Development.Module)
  _cp_python_has_numpy(_cp_numpy)
endif()
if(Python3_FOUND AND _cp_numpy)
  find_package(pybind11 CONFIG QUIET)
  if(pybind11_FOUND)
    set(CONFORMAL_POSE_PYTHON_DEPS_FOUND ON)
  endif()
endif()
if(NOT CONFORMAL_POSE_PYTHON_DEPS_FOUND)
  message(STATUS "conformal_pose: Python module off (needs python3-dev, python3-numpy, pybind11-dev)")
endif()
