# An outside project that uses an installed rewam: what an embedding application writes.
cmake_minimum_required(VERSION 3.20)
project(rewam_consumer LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 17)
find_package(rewam 0.1 REQUIRED)
add_executable(consumer main.cc)
target_link_libraries(consumer PRIVATE rewam::refine)
add_executable(plan_example plan_example.cc)
target_link_libraries(plan_example PRIVATE rewam::planner)
# A refiner-only application: rewam::refine alone, which must bring no libtorch (run_consumer_test.cmake: ldd).
add_executable(refine_only refine_only.cc)
target_link_libraries(refine_only PRIVATE rewam::refine)
