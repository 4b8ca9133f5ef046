find_package(GTest REQUIRED)
find_package(pugixml REQUIRED)
include(GoogleTest)

# One test executable per layer; tests mirror the source tree.
add_executable(rewam_core_tests
  core/geometry_test.cc
  core/trajectory_test.cc
  core/scene_io_test.cc
  core/commonroad_test.cc
  core/plan_render_test.cc
)
target_link_libraries(rewam_core_tests PRIVATE rewam::core pugixml::pugixml GTest::gtest_main rewam_warnings)
target_compile_definitions(rewam_core_tests PRIVATE REWAM_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
gtest_discover_tests(rewam_core_tests DISCOVERY_TIMEOUT 60)

# The ReWAM model (tiny models, seconds).
add_executable(rewam_model_tests
  core/model/model_test.cc
  core/model/level_embedding_test.cc
)
target_link_libraries(rewam_model_tests PRIVATE rewam::model GTest::gtest_main rewam_warnings)
gtest_discover_tests(rewam_model_tests DISCOVERY_TIMEOUT 60)
# Data-parallel training over c10d (Gloo) on loopback, the ranks as threads (issue 24).
add_executable(rewam_distributed_tests core/model/distributed_test.cc)
target_link_libraries(rewam_distributed_tests PRIVATE rewam::model GTest::gtest_main rewam_warnings)
gtest_discover_tests(rewam_distributed_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)
# Forging a checkpoint of another format version needs libtorch's archive API: the one test that sees torch headers.
find_package(Torch REQUIRED)
find_package(ZLIB REQUIRED)  # the corrupted-weights test recomputes a zip entry's CRC-32
add_executable(rewam_model_format_tests core/model/model_format_test.cc)
target_link_libraries(rewam_model_format_tests PRIVATE rewam::model ${TORCH_LIBRARIES} GTest::gtest_main ZLIB::ZLIB)
target_compile_definitions(rewam_model_format_tests PRIVATE REWAM_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
gtest_discover_tests(rewam_model_format_tests DISCOVERY_TIMEOUT 60)
target_sources(rewam_core_tests PRIVATE core/synthetic_test.cc core/interaction_test.cc)  # issue 3

add_executable(rewam_cli_tests cli/cli_test.cc)
target_link_libraries(rewam_cli_tests PRIVATE GTest::gtest_main rewam_warnings)
target_compile_definitions(rewam_cli_tests PRIVATE REWAM_CLI="$<TARGET_FILE:rewam>"
                                                   REWAM_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
add_dependencies(rewam_cli_tests rewam)
gtest_discover_tests(rewam_cli_tests DISCOVERY_TIMEOUT 60)

# The installed package works for an outside project: install into a scratch prefix, then configure, build and run
# tests/consumer against it (find_package(rewam) + rewam::refine).
add_test(NAME install_and_consume
         COMMAND ${CMAKE_COMMAND} -DBUILD_DIR=${PROJECT_BINARY_DIR} -DSOURCE_DIR=${CMAKE_CURRENT_SOURCE_DIR}/consumer
                 -DWORK_DIR=${PROJECT_BINARY_DIR}/consumer-test -DCXX=${CMAKE_CXX_COMPILER}
                 -DDATA=${PROJECT_SOURCE_DIR}/data/commonroad-fixtures/ZAM_Fixture-3_1_T-1.xml
                 -P ${CMAKE_CURRENT_SOURCE_DIR}/consumer/run_consumer_test.cmake)
set_tests_properties(install_and_consume PROPERTIES TIMEOUT 600)

# Data-parallel `rewam train` with ranks as processes (issue 24).
add_executable(rewam_train_dist_cli_tests cli/train_dist_cli_test.cc)
target_link_libraries(rewam_train_dist_cli_tests PRIVATE rewam::model GTest::gtest_main rewam_warnings)
target_compile_definitions(rewam_train_dist_cli_tests PRIVATE REWAM_CLI="$<TARGET_FILE:rewam>")
add_dependencies(rewam_train_dist_cli_tests rewam)
gtest_discover_tests(rewam_train_dist_cli_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 900)

# Evaluation (PDMS): issue 4.
add_executable(rewam_eval_tests core/eval/savgol_test.cc core/eval/simulator_test.cc core/eval/pdms_test.cc
  core/eval/plans_io_test.cc)
find_package(nlohmann_json 3.9 REQUIRED)
target_link_libraries(rewam_eval_tests PRIVATE rewam::core GTest::gtest_main nlohmann_json::nlohmann_json rewam_warnings)
target_compile_definitions(rewam_eval_tests PRIVATE REWAM_TEST_DATA_DIR="${CMAKE_CURRENT_SOURCE_DIR}/data")
gtest_discover_tests(rewam_eval_tests DISCOVERY_TIMEOUT 60)
add_executable(rewam_eval_cli_tests cli/eval_cli_test.cc)
target_link_libraries(rewam_eval_cli_tests PRIVATE GTest::gtest_main rewam_warnings)
target_compile_definitions(rewam_eval_cli_tests PRIVATE REWAM_CLI="$<TARGET_FILE:rewam>")
add_dependencies(rewam_eval_cli_tests rewam)
gtest_discover_tests(rewam_eval_cli_tests DISCOVERY_TIMEOUT 60)
# The scenario-benchmark harness (benchmarks/harness).
if(REWAM_BUILD_BENCHMARKS)
  add_executable(rewam_bench_harness_tests benchmarks/harness_test.cc)
  target_link_libraries(rewam_bench_harness_tests PRIVATE rewam_bench_harness GTest::gtest_main rewam_warnings)
  gtest_discover_tests(rewam_bench_harness_tests DISCOVERY_TIMEOUT 60)
endif()

add_executable(rewam_solvers_tests
  solvers/problem_test.cc
  solvers/conformance_test.cc
  solvers/solver_behaviour_test.cc
  solvers/warm_start_test.cc
)
target_link_libraries(rewam_solvers_tests PRIVATE rewam::solvers GTest::gtest_main rewam_warnings)
gtest_discover_tests(rewam_solvers_tests DISCOVERY_TIMEOUT 60)
if(TARGET rewam_ipopt_eigen_ldlt)
  add_executable(rewam_ipopt_eigen_ldlt_tests solvers/ipopt_eigen_ldlt_test.cc)
  target_link_libraries(rewam_ipopt_eigen_ldlt_tests PRIVATE GTest::gtest_main Eigen3::Eigen ${CMAKE_DL_LIBS}
                                                             rewam_warnings)
  target_compile_definitions(rewam_ipopt_eigen_ldlt_tests PRIVATE
    REWAM_IPOPT_LDLT_MODULE="$<TARGET_FILE:rewam_ipopt_eigen_ldlt>")
  add_dependencies(rewam_ipopt_eigen_ldlt_tests rewam_ipopt_eigen_ldlt)
  gtest_discover_tests(rewam_ipopt_eigen_ldlt_tests DISCOVERY_TIMEOUT 60)
endif()

# Refiner (issue 6).
add_executable(rewam_refine_tests refine/refiner_test.cc refine/refiner_parts_test.cc refine/swept_collision_test.cc
                                  refine/warm_start_test.cc refine/formulation_choice_test.cc)
target_include_directories(rewam_refine_tests PRIVATE ${PROJECT_SOURCE_DIR}/refine/src)
target_link_libraries(rewam_refine_tests PRIVATE rewam::refine GTest::gtest_main rewam_warnings)
target_compile_definitions(rewam_refine_tests PRIVATE REWAM_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
gtest_discover_tests(rewam_refine_tests DISCOVERY_TIMEOUT 60)
# The refiner on other grids than NAVSIM's (issue 26).
add_executable(rewam_horizon_tests refine/horizon_test.cc)
target_include_directories(rewam_horizon_tests PRIVATE ${PROJECT_SOURCE_DIR}/refine/src)
target_link_libraries(rewam_horizon_tests PRIVATE rewam::refine GTest::gtest_main rewam_warnings)
gtest_discover_tests(rewam_horizon_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 300)
# The property test of the refiner's verdict against an independent checker (issue 28; the long run is
# benchmarks/bench_feasible.cc).
add_executable(rewam_feasibility_tests refine/feasibility_property_test.cc)
target_link_libraries(rewam_feasibility_tests PRIVATE rewam::refine GTest::gtest_main rewam_warnings)
target_compile_definitions(rewam_feasibility_tests PRIVATE REWAM_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
gtest_discover_tests(rewam_feasibility_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 300)
add_executable(rewam_refine_cli_tests cli/refine_cli_test.cc)
target_link_libraries(rewam_refine_cli_tests PRIVATE GTest::gtest_main rewam_warnings)
target_compile_definitions(rewam_refine_cli_tests PRIVATE REWAM_CLI="$<TARGET_FILE:rewam>")
add_dependencies(rewam_refine_cli_tests rewam)
gtest_discover_tests(rewam_refine_cli_tests DISCOVERY_TIMEOUT 60)
# Plan-and-refine (issue 8).
add_executable(rewam_planner_tests refine/planner_test.cc)
target_link_libraries(rewam_planner_tests PRIVATE rewam::planner GTest::gtest_main nlohmann_json::nlohmann_json rewam_warnings)
gtest_discover_tests(rewam_planner_tests DISCOVERY_TIMEOUT 60)
add_executable(rewam_plan_cli_tests cli/plan_cli_test.cc)
target_link_libraries(rewam_plan_cli_tests PRIVATE GTest::gtest_main rewam_warnings)
target_compile_definitions(rewam_plan_cli_tests PRIVATE REWAM_CLI="$<TARGET_FILE:rewam>")
add_dependencies(rewam_plan_cli_tests rewam)
gtest_discover_tests(rewam_plan_cli_tests DISCOVERY_TIMEOUT 60)

# The fuzzers' seed corpora and the inputs they found (tests/fuzz/), replayed with the normal build.
add_executable(rewam_fuzz_regression_tests fuzz/regression_test.cc)
target_link_libraries(rewam_fuzz_regression_tests PRIVATE rewam::model GTest::gtest_main rewam_warnings)
target_include_directories(rewam_fuzz_regression_tests PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/fuzz)
target_compile_definitions(rewam_fuzz_regression_tests PRIVATE REWAM_FUZZ_DIR="${CMAKE_CURRENT_SOURCE_DIR}/fuzz")
gtest_discover_tests(rewam_fuzz_regression_tests DISCOVERY_TIMEOUT 60)
