# Micro and scenario benchmarks (Google Benchmark). Programs that report; never run as tests.
find_package(benchmark REQUIRED)
add_executable(bench_geometry micro/bench_geometry.cc)
target_link_libraries(bench_geometry PRIVATE rewam::core benchmark::benchmark rewam_warnings)
# ReWAM model latency and training throughput (a reporting program).
add_executable(bench_model bench_model.cc)
target_link_libraries(bench_model PRIVATE rewam::model rewam_warnings)
add_executable(bench_generate bench_generate.cc)  # issue 3: synthetic scenes per second
target_link_libraries(bench_generate PRIVATE rewam::core rewam_warnings)
