# The Python module `conformal_pose` (pybind11 + numpy): a component outside the Eigen-only core.
# Build tree: ${CMAKE_CURRENT_BINARY_DIR}/conformal_pose is an importable package. Install:
# `cmake --install <build> --component python` puts the package into CONFORMAL_POSE_PYTHON_INSTALL_DIR
# (default: the interpreter's platlib, /usr/local/lib/python3.X/dist-packages on Debian), which
# tools/install-python.sh does.
if(NOT Python3_FOUND)
  find_package(Python3 3.7 REQUIRED COMPONENTS Interpreter Development.Module)
endif()
find_package(pybind11 CONFIG REQUIRED)

if(NOT CONFORMAL_POSE_PYTHON_INSTALL_DIR)
  execute_process(COMMAND "${Python3_EXECUTABLE}" -c "import sysconfig; print(sysconfig.get_path('platlib'))"
                  OUTPUT_VARIABLE _cp_platlib OUTPUT_STRIP_TRAILING_WHITESPACE RESULT_VARIABLE _cp_rc)
  if(NOT _cp_rc EQUAL 0 OR NOT _cp_platlib)
    set(_cp_platlib "${Python3_SITEARCH}")
  endif()
  set(CONFORMAL_POSE_PYTHON_INSTALL_DIR "${_cp_platlib}" CACHE PATH "Where the conformal_pose package is installed")
endif()

set(_cp_pkg ${CMAKE_CURRENT_BINARY_DIR}/conformal_pose)
# NO_EXTRAS: no link-time optimisation (minutes on two cores, nothing measurable gained here).
pybind11_add_module(conformal_pose_python MODULE NO_EXTRAS src/module.cpp src/calibration.cpp src/estimator.cpp
                    src/pnp_batch.cpp src/metrics.cpp src/symmetry.cpp
                    src/picture.cpp)
set_target_properties(conformal_pose_python PROPERTIES OUTPUT_NAME _core LIBRARY_OUTPUT_DIRECTORY ${_cp_pkg})
target_link_libraries(conformal_pose_python PRIVATE ${CONFORMAL_POSE_LINK} conformal_pose_dev_flags)
target_compile_options(conformal_pose_python PRIVATE -O3)
find_package(Threads REQUIRED)
target_link_libraries(conformal_pose_python PRIVATE Threads::Threads)

# The package's Python files and its types (PEP 561: *.pyi, py.typed).
file(GLOB _cp_py_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/conformal_pose/*.py
     ${CMAKE_CURRENT_SOURCE_DIR}/conformal_pose/*.pyi ${CMAKE_CURRENT_SOURCE_DIR}/conformal_pose/py.typed)
foreach(f ${_cp_py_sources})
  get_filename_component(n ${f} NAME)
  configure_file(${f} ${_cp_pkg}/${n} COPYONLY)
endforeach()

install(TARGETS conformal_pose_python LIBRARY DESTINATION ${CONFORMAL_POSE_PYTHON_INSTALL_DIR}/conformal_pose
        COMPONENT python EXCLUDE_FROM_ALL)
install(FILES ${_cp_py_sources} DESTINATION ${CONFORMAL_POSE_PYTHON_INSTALL_DIR}/conformal_pose
        COMPONENT python EXCLUDE_FROM_ALL)
