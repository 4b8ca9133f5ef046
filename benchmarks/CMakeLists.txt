# Micro and scenario benchmarks (Google Benchmark). Programs that report; never run as tests.
find_package(benchmark REQUIRED)
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/micro/bench_geometry.cc)
  add_executable(bench_geometry micro/bench_geometry.cc)
  target_link_libraries(bench_geometry PRIVATE rewam::core benchmark::benchmark rewam_warnings)
endif()
# Solver backends: a reporting program (medians and p95 of one run), see its header.
add_executable(bench_solvers bench_solvers.cc)
target_link_libraries(bench_solvers PRIVATE rewam::solvers rewam_warnings)
# The LD_PRELOAD shim that times MUMPS calls (see its header); needs MUMPS' C header from libmumps-dev.
find_path(REWAM_DMUMPS_INCLUDE dmumps_c.h PATH_SUFFIXES mumps-seq mumps)
if(REWAM_WITH_IPOPT AND REWAM_DMUMPS_INCLUDE)
  add_library(mumps_call_timer MODULE tools/mumps_call_timer.cc)
  target_include_directories(mumps_call_timer SYSTEM PRIVATE ${REWAM_DMUMPS_INCLUDE})
  target_link_libraries(mumps_call_timer PRIVATE ${CMAKE_DL_LIBS} rewam_warnings)
endif()
# The refiner (issue 6): a reporting program, see its header.
add_executable(bench_refine bench_refine.cc)
target_link_libraries(bench_refine PRIVATE rewam::refine rewam_warnings)
target_compile_definitions(bench_refine PRIVATE REWAM_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
