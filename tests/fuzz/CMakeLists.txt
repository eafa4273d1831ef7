# Built only with clang and NMPC_FUZZ=ON (scripts/fuzz.sh): the library is then compiled with
# -fsanitize=fuzzer-no-link,address,undefined and this target links libFuzzer.
add_executable(fuzz_scenario fuzz_scenario.cpp)
target_link_libraries(fuzz_scenario PRIVATE nmpc)
target_compile_options(fuzz_scenario PRIVATE -fsanitize=fuzzer,address,undefined)
target_link_options(fuzz_scenario PRIVATE -fsanitize=fuzzer,address,undefined)
