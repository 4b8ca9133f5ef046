# libFuzzer harnesses (REWAM_BUILD_FUZZERS=ON, clang only; scripts/fuzz.sh builds and runs one). The project's
# libraries are compiled with -fsanitize=fuzzer-no-link,address,undefined by the top-level option; each harness
# links libFuzzer's main. Seed corpora: corpus/NAME/.
foreach(name scene plans commonroad)
  add_executable(fuzz_${name} fuzz_${name}.cc)
  target_link_libraries(fuzz_${name} PRIVATE rewam::core)
endforeach()
add_executable(fuzz_model fuzz_model.cc)
target_link_libraries(fuzz_model PRIVATE rewam::model)
foreach(name scene plans commonroad model)
  target_compile_options(fuzz_${name} PRIVATE -fsanitize=fuzzer)
  target_link_options(fuzz_${name} PRIVATE -fsanitize=fuzzer)
endforeach()
