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

# The ReWAM model (tiny models, seconds).
add_executable(rewam_model_tests
  core/model/model_test.cc
)
target_link_libraries(rewam_model_tests PRIVATE rewam::model GTest::gtest_main rewam_warnings)
gtest_discover_tests(rewam_model_tests DISCOVERY_TIMEOUT 60)
target_sources(rewam_core_tests PRIVATE core/synthetic_test.cc core/interaction_test.cc)  # issue 3
