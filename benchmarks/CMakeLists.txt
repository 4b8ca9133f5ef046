# Micro and scenario benchmarks (Google Benchmark). Programs that report; never run as tests.
find_package(benchmark REQUIRED)
add_executable(bench_geometry micro/bench_geometry.cc)
target_link_libraries(bench_geometry PRIVATE rewam::core benchmark::benchmark rewam_warnings)
# ReWAM model latency and training throughput (a reporting program).
add_executable(bench_model bench_model.cc)
target_link_libraries(bench_model PRIVATE rewam::model rewam_warnings)
add_executable(bench_generate bench_generate.cc)  # issue 3: synthetic scenes per second
target_link_libraries(bench_generate PRIVATE rewam::core rewam_warnings)
# PDMS throughput (issue 4): a reporting program, not Google Benchmark.
add_executable(bench_pdms bench_pdms.cc)
target_link_libraries(bench_pdms PRIVATE rewam::core rewam_warnings)

# The scenario-benchmark harness: isolated runs, self-describing logs, CSV / Markdown / SVG reports.
find_package(nlohmann_json 3.9 REQUIRED)
# The commit a report names is taken at build time (tools/git_commit.cmake), not at configure time.
add_custom_target(rewam_git_commit
  COMMAND ${CMAKE_COMMAND} -DSOURCE_DIR=${PROJECT_SOURCE_DIR} -DOUT=${CMAKE_CURRENT_BINARY_DIR}/git_commit.h
          -P ${CMAKE_CURRENT_SOURCE_DIR}/tools/git_commit.cmake
  BYPRODUCTS ${CMAKE_CURRENT_BINARY_DIR}/git_commit.h
  COMMENT "Recording the git commit for benchmark reports")
add_library(rewam_bench_harness STATIC harness/harness.cc)
add_dependencies(rewam_bench_harness rewam_git_commit)
target_include_directories(rewam_bench_harness PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/harness
                                               PRIVATE ${CMAKE_CURRENT_BINARY_DIR})
target_link_libraries(rewam_bench_harness PRIVATE nlohmann_json::nlohmann_json rewam_warnings)
target_compile_definitions(rewam_bench_harness PRIVATE REWAM_VERSION_STRING="${PROJECT_VERSION}")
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
# MUMPS against Eigen's LDL^T on Ipopt's augmented system (why the refiner's Ipopt uses the latter).
find_library(REWAM_DMUMPS_LIBRARY NAMES dmumps_seq dmumps)
if(REWAM_WITH_IPOPT AND REWAM_DMUMPS_INCLUDE AND REWAM_DMUMPS_LIBRARY)
  add_executable(bench_linear_solvers micro/bench_linear_solvers.cc)
  target_include_directories(bench_linear_solvers SYSTEM PRIVATE ${REWAM_DMUMPS_INCLUDE})
  target_link_libraries(bench_linear_solvers PRIVATE rewam::solvers ${REWAM_DMUMPS_LIBRARY} benchmark::benchmark
                                                     rewam_warnings)
endif()
# One trajectory solve per backend swept over the horizon (issue 9; the refiner's own grid is fixed at 40 steps).
add_executable(bench_horizon micro/bench_horizon.cc)
target_link_libraries(bench_horizon PRIVATE rewam::refine benchmark::benchmark rewam_warnings)
# The refiner (issue 6): a reporting program, see its header.
add_executable(bench_replan bench_replan.cc)  # issue 26: 10 Hz receding horizon, cold against warm start
target_link_libraries(bench_replan PRIVATE rewam::refine rewam_bench_harness rewam_warnings)
add_executable(bench_refine bench_refine.cc)
target_link_libraries(bench_refine PRIVATE rewam::refine rewam_bench_harness rewam_warnings)
target_compile_definitions(bench_refine PRIVATE REWAM_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
# Hot paths per scene (issue 9): drivable field, PDMS context and scoring, model forward (Google Benchmark).
add_executable(bench_hotpaths micro/bench_hotpaths.cc)
target_link_libraries(bench_hotpaths PRIVATE rewam::refine rewam::model benchmark::benchmark rewam_warnings)
target_compile_definitions(bench_hotpaths PRIVATE REWAM_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
# Plan-and-refine (issue 8): time per scene of the Planner and of each stage (a reporting program).
add_executable(bench_plan bench_plan.cc)
target_link_libraries(bench_plan PRIVATE rewam::planner rewam_bench_harness rewam_warnings)
target_compile_definitions(bench_plan PRIVATE REWAM_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
# The interaction-intensity score and its parts per scene, CSV (a reporting program; scripts/interaction_report.py).
add_executable(interaction_parts interaction_parts.cc)
target_link_libraries(interaction_parts PRIVATE rewam::core rewam_warnings)
# Reliability of the refiner's verdict and deadlines (issue 28): a reporting program, see its header.
add_executable(bench_feasible bench_feasible.cc)
target_link_libraries(bench_feasible PRIVATE rewam::refine rewam_warnings)
target_compile_definitions(bench_feasible PRIVATE REWAM_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
