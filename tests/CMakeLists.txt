find_package(GTest REQUIRED)
include(GoogleTest)

# One test executable per layer; tests mirror the source tree.
add_executable(rewam_core_tests
  core/geometry_test.cc
)
target_link_libraries(rewam_core_tests PRIVATE rewam::core GTest::gtest_main rewam_warnings)
target_compile_definitions(rewam_core_tests PRIVATE REWAM_TEST_DATA_DIR="${CMAKE_CURRENT_SOURCE_DIR}/data"
                                                    REWAM_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
gtest_discover_tests(rewam_core_tests DISCOVERY_TIMEOUT 60)

# Evaluation (PDMS): issue 4.
add_executable(rewam_eval_tests core/eval/savgol_test.cc core/eval/simulator_test.cc core/eval/pdms_test.cc
  core/eval/plans_io_test.cc)
find_package(nlohmann_json 3.9 REQUIRED)
target_link_libraries(rewam_eval_tests PRIVATE rewam::core GTest::gtest_main nlohmann_json::nlohmann_json rewam_warnings)
target_compile_definitions(rewam_eval_tests PRIVATE REWAM_TEST_DATA_DIR="${CMAKE_CURRENT_SOURCE_DIR}/data")
gtest_discover_tests(rewam_eval_tests DISCOVERY_TIMEOUT 60)
