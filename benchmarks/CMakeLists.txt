# Micro and scenario benchmarks (Google Benchmark). Programs that report; never run as tests.
find_package(benchmark REQUIRED)
add_executable(bench_geometry micro/bench_geometry.cc)
target_link_libraries(bench_geometry PRIVATE rewam::core benchmark::benchmark rewam_warnings)
add_executable(bench_generate bench_generate.cc)  # issue 3: synthetic scenes per second
target_link_libraries(bench_generate PRIVATE rewam::core rewam_warnings)
# PDMS throughput (issue 4): a reporting program, not Google Benchmark.
add_executable(bench_pdms bench_pdms.cc)
target_link_libraries(bench_pdms PRIVATE rewam::core rewam_warnings)
