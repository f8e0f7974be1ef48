# libFuzzer targets (clang, -DCRITIQ_FUZZ=ON; run by scripts/fuzz.sh).
foreach(name fuzz_policy fuzz_config fuzz_perturb fuzz_checkpoint fuzz_buffers fuzz_resume fuzz_npy fuzz_state fuzz_channel)
  add_executable(${name} ${name}.cc)
  target_compile_options(${name} PRIVATE -fsanitize=fuzzer)
  target_link_options(${name} PRIVATE -fsanitize=fuzzer)
  target_link_libraries(${name} PRIVATE critiq_learners)
endforeach()
target_link_libraries(fuzz_channel PRIVATE critiq_serve)
