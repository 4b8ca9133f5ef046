cmake_minimum_required(VERSION 3.20)
project(rewam VERSION 0.1.0 DESCRIPTION "Interactive level-k motion planning with solver-backed refinement"
        LANGUAGES CXX)

option(REWAM_WITH_IPOPT "Build the Ipopt backend" ON)
option(REWAM_WITH_CERES "Build the Ceres backend" ON)
option(REWAM_WITH_NLOPT "Build the NLopt backend" ON)
option(REWAM_BUILD_TESTS "Build the tests" ON)
option(REWAM_BUILD_BENCHMARKS "Build the benchmarks" ON)
option(BUILD_SHARED_LIBS "Build shared libraries (keeps solver and model dependencies private)" ON)
option(REWAM_BUILD_FUZZERS "Build the libFuzzer harnesses in tests/fuzz (clang only; scripts/fuzz.sh)" OFF)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)

include(GNUInstallDirs)
include(CMakePackageConfigHelpers)

# Installed binaries find the project's own shared libraries.
set(CMAKE_INSTALL_RPATH "$ORIGIN/../${CMAKE_INSTALL_LIBDIR}")
set(CMAKE_INSTALL_RPATH_USE_LINK_PATH ON)

# Warnings: on for the project's own targets, errors in CI builds.
add_library(rewam_warnings INTERFACE)
target_compile_options(rewam_warnings INTERFACE -Wall -Wextra -Wpedantic -Wshadow -Wnon-virtual-dtor
                       -Wold-style-cast -Wcast-align -Woverloaded-virtual)
option(REWAM_WERROR "Treat warnings as errors" OFF)
if(REWAM_WERROR)
  target_compile_options(rewam_warnings INTERFACE -Werror)
endif()

find_package(Eigen3 3.3 REQUIRED NO_MODULE)

# Fuzzing: every target is instrumented for libFuzzer's coverage and checked by ASan + UBSan (any UB aborts).
if(REWAM_BUILD_FUZZERS)
  if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    message(FATAL_ERROR "REWAM_BUILD_FUZZERS needs clang (libFuzzer); configure with -DCMAKE_CXX_COMPILER=clang++")
  endif()
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
endif()

add_subdirectory(core)
add_subdirectory(solvers)
add_subdirectory(refine)
add_subdirectory(planner)
add_subdirectory(bindings_cli)

# ---- install and export -------------------------------------------------------------------------------------------
install(TARGETS rewam_warnings EXPORT rewamTargets)
install(EXPORT rewamTargets NAMESPACE rewam:: DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/rewam)
configure_package_config_file(cmake/rewamConfig.cmake.in ${CMAKE_CURRENT_BINARY_DIR}/rewamConfig.cmake
                              INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/rewam)
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/rewamConfigVersion.cmake
                                 COMPATIBILITY SameMinorVersion)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/rewamConfig.cmake ${CMAKE_CURRENT_BINARY_DIR}/rewamConfigVersion.cmake
        DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/rewam)

if(REWAM_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(REWAM_BUILD_BENCHMARKS)
  add_subdirectory(benchmarks)
endif()
if(REWAM_BUILD_FUZZERS)
  add_subdirectory(tests/fuzz)
endif()

# The Python module `rewam` (bindings_cli/python): AUTO builds it where pybind11, the Python headers and NumPy are
# found, ON requires them, OFF skips it. Last, so that its pytest tests see enable_testing().
set(REWAM_BUILD_PYTHON AUTO CACHE STRING "Build the Python module rewam: AUTO, ON or OFF")
string(TOUPPER "${REWAM_BUILD_PYTHON}" REWAM_BUILD_PYTHON)
if(REWAM_BUILD_PYTHON MATCHES "^(ON|1|TRUE|YES)$")
  set(REWAM_BUILD_PYTHON ON)
endif()
if(NOT REWAM_BUILD_PYTHON MATCHES "^(OFF|0|FALSE|NO)$")
  add_subdirectory(bindings_cli/python)
endif()
