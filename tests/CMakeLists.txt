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

add_executable(rewam_solvers_tests
  solvers/problem_test.cc
  solvers/conformance_test.cc
  solvers/solver_behaviour_test.cc
)
target_link_libraries(rewam_solvers_tests PRIVATE rewam::solvers GTest::gtest_main rewam_warnings)
gtest_discover_tests(rewam_solvers_tests DISCOVERY_TIMEOUT 60)
