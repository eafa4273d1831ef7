# Built only with clang and NMPC_FUZZ=ON (scripts/fuzz.sh): the library is then compiled with -fsanitize=fuzzer-no-link,address,undefined and these targets
# link libFuzzer: the scenario parser, and the text-model expression parser.
foreach(target fuzz_scenario fuzz_expression)
  add_executable(${target} ${target}.cpp)
  target_link_libraries(${target} PRIVATE nmpc)
  target_compile_options(${target} PRIVATE -fsanitize=fuzzer,address,undefined)
  target_link_options(${target} PRIVATE -fsanitize=fuzzer,address,undefined)
endforeach()
