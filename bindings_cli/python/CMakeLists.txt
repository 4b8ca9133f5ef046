# The Python module `rewam` (pybind11): scenes, the refiner, the PDM Score and the planner from NumPy.
# REWAM_BUILD_PYTHON (top level): AUTO builds it where pybind11, the Python headers and NumPy are found; ON requires
# them; OFF skips this directory.
#
# The interpreter: Python3_EXECUTABLE, by default /usr/bin/python3 when it exists (Debian's, which has python3-numpy
# and python3-pytest), else the first python3 on PATH.
if(NOT DEFINED Python3_EXECUTABLE AND EXISTS /usr/bin/python3)
  set(Python3_EXECUTABLE /usr/bin/python3 CACHE FILEPATH "Python interpreter of the rewam module")
endif()
set(_rewam_py_mode QUIET)
if(REWAM_BUILD_PYTHON STREQUAL "ON")
  set(_rewam_py_mode REQUIRED)
endif()
find_package(Python3 3.8 COMPONENTS Interpreter Development.Module NumPy ${_rewam_py_mode})
if(Python3_FOUND)
  find_package(pybind11 2.6 CONFIG ${_rewam_py_mode})
endif()
if(NOT Python3_FOUND OR NOT pybind11_FOUND)
  message(STATUS "rewam Python module: skipped (needs pybind11-dev, python3-dev and python3-numpy; "
                 "REWAM_BUILD_PYTHON=ON makes this an error)")
  return()
endif()

# NO_EXTRAS: no link-time optimisation (its serial LTRANS jobs slow the link and warn) and no stripping.
pybind11_add_module(rewam_python MODULE NO_EXTRAS
  module.cc
  convert.cc
  py_scene.cc
  py_refine.cc
  py_pdms.cc
  py_planner.cc
)
target_include_directories(rewam_python PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(rewam_python PRIVATE rewam::planner rewam::refine rewam::model rewam::core Python3::NumPy rewam_warnings)
# The build tree's module sits alone in build/python, so PYTHONPATH=build/python imports exactly it.
set(REWAM_PYTHON_BUILD_DIR ${PROJECT_BINARY_DIR}/python)
set_target_properties(rewam_python PROPERTIES OUTPUT_NAME rewam LIBRARY_OUTPUT_DIRECTORY ${REWAM_PYTHON_BUILD_DIR})
target_compile_definitions(rewam_python PRIVATE REWAM_PY_VERSION="${PROJECT_VERSION}")

# Install: into <prefix>/<the interpreter's platlib relative to its own prefix> (Debian's /usr/bin/python3:
# lib/python3.11/dist-packages, so `--prefix /usr/local` puts it on that interpreter's sys.path), or
# REWAM_PYTHON_INSTALL_DIR (relative to the prefix, or absolute).
execute_process(
  COMMAND ${Python3_EXECUTABLE} -c
          "import os, sysconfig; print(os.path.relpath(sysconfig.get_path('platlib'), sysconfig.get_path('data')))"
  OUTPUT_VARIABLE _rewam_platlib OUTPUT_STRIP_TRAILING_WHITESPACE RESULT_VARIABLE _rewam_rc)
if(NOT _rewam_rc EQUAL 0 OR _rewam_platlib STREQUAL "")
  set(_rewam_platlib ${CMAKE_INSTALL_LIBDIR}/python${Python3_VERSION_MAJOR}.${Python3_VERSION_MINOR}/site-packages)
endif()
set(REWAM_PYTHON_INSTALL_DIR ${_rewam_platlib} CACHE STRING
    "Where cmake --install puts the Python module (relative to the prefix, or absolute)")
if(IS_ABSOLUTE ${REWAM_PYTHON_INSTALL_DIR})
  set(_rewam_rpath ${CMAKE_INSTALL_FULL_LIBDIR})
else()
  file(RELATIVE_PATH _rewam_rel /prefix/${REWAM_PYTHON_INSTALL_DIR} /prefix/${CMAKE_INSTALL_LIBDIR})
  set(_rewam_rpath "$ORIGIN/${_rewam_rel}")
endif()
set_target_properties(rewam_python PROPERTIES INSTALL_RPATH "${_rewam_rpath}")
install(TARGETS rewam_python LIBRARY DESTINATION ${REWAM_PYTHON_INSTALL_DIR})
message(STATUS "rewam Python module: ${Python3_EXECUTABLE} (${Python3_VERSION}), installs to "
               "${REWAM_PYTHON_INSTALL_DIR}")

if(REWAM_BUILD_TESTS)
  # pytest (Debian python3-pytest) on the build tree's module, one ctest per test file.
  execute_process(COMMAND ${Python3_EXECUTABLE} -c "import pytest" RESULT_VARIABLE _rewam_pytest
                  OUTPUT_QUIET ERROR_QUIET)
  if(NOT _rewam_pytest EQUAL 0)
    message(WARNING "rewam Python tests: ${Python3_EXECUTABLE} has no pytest (Debian python3-pytest); not added")
  else()
    file(MAKE_DIRECTORY ${PROJECT_BINARY_DIR}/python-tests)  # pytest makes only the last level of --basetemp
    file(GLOB _rewam_py_tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/tests/test_*.py)
    foreach(_t ${_rewam_py_tests})
      get_filename_component(_name ${_t} NAME_WE)
      add_test(NAME python_${_name}
               COMMAND ${Python3_EXECUTABLE} -m pytest -q -p no:cacheprovider
                       --basetemp=${PROJECT_BINARY_DIR}/python-tests/${_name} ${_t}
               WORKING_DIRECTORY ${PROJECT_BINARY_DIR})
      set_tests_properties(python_${_name} PROPERTIES TIMEOUT 900 ENVIRONMENT
        "PYTHONPATH=${REWAM_PYTHON_BUILD_DIR};REWAM_CLI=$<TARGET_FILE:rewam>;REWAM_SOURCE_DIR=${PROJECT_SOURCE_DIR};REWAM_BUILD_DIR=${PROJECT_BINARY_DIR};REWAM_CMAKE=${CMAKE_COMMAND};MPLBACKEND=Agg;OPENBLAS_NUM_THREADS=1")
    endforeach()
  endif()
endif()
