# ctest: unit, contract and learning tests.
include(GoogleTest)

function(critiq_test name)
  add_executable(${name} ${name}.cc)
  target_link_libraries(${name} PRIVATE critiq_learners GTest::gtest_main)
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 30 PROPERTIES TIMEOUT 300 ${ARGN})
endfunction()

critiq_test(env_test)
critiq_test(teacher_test)

# MLP, losses and optimisers; the benchmark binary once with a tiny budget, as a smoke test.
critiq_test(mlp_test)
add_test(NAME bench_mlp_smoke COMMAND bench_mlp --seconds 0.05)
set_tests_properties(bench_mlp_smoke PROPERTIES TIMEOUT 60)
critiq_test(imitation_test)
critiq_test(cli_test)
# Settings tables, the binary file formats, the discriminator and the critical-state test.
critiq_test(settings_test)
critiq_test(binary_io_test)
critiq_test(npy_test)
critiq_test(discriminator_test)
# One test file per library source: the run folder, metrics table, worker pool, rollouts, lanes,
# and evaluate's job (policies by name, the searcher ceiling, traces).
critiq_test(run_io_test)
critiq_test(metrics_test)
critiq_test(worker_pool_test)
critiq_test(rollout_test)
critiq_test(collector_test)
critiq_test(evaluate_job_test)
target_link_libraries(evaluate_job_test PRIVATE critiq_evaluate)
# A checkpoint on a full file system (a small tmpfs: needs root, else skipped).
critiq_test(full_disk_test)
foreach(name cli_test full_disk_test)
  target_compile_definitions(${name} PRIVATE CRITIQ_BUILD_DIR="${CMAKE_BINARY_DIR}")
  add_dependencies(${name} evaluate critiq_train bench_sim retry_train)
endforeach()

# Pendulum, the replay buffer and SAC, ReTRy's banks and loop; the learning checks are labelled slow.
critiq_test(pendulum_test)
critiq_test(state_bank_test)
foreach(name sac_test retry_test)
  add_executable(${name} ${name}.cc)
  target_link_libraries(${name} PRIVATE critiq_learners GTest::gtest_main)
  gtest_discover_tests(${name} TEST_FILTER "-*Slow*:*Experiment*" DISCOVERY_TIMEOUT 30 PROPERTIES TIMEOUT 300)
  gtest_discover_tests(${name} TEST_FILTER "*Slow*" DISCOVERY_TIMEOUT 30
                       PROPERTIES TIMEOUT 1200 LABELS slow)
  gtest_discover_tests(${name} TEST_FILTER "*Experiment*" DISCOVERY_TIMEOUT 30
                       PROPERTIES TIMEOUT 1200 LABELS experiment)
endforeach()
add_test(NAME bench_sac_smoke COMMAND bench_sac --steps 300 --seconds 0.05)
set_tests_properties(bench_sac_smoke PROPERTIES TIMEOUT 60)

# Offscreen rendering (OSMesa must work: no skip without it), PNG files, robustness perturbations.
critiq_test(renderer_test)
target_link_libraries(renderer_test PRIVATE critiq_render)
critiq_test(perturbation_test)
# Hostile files: a table of corruptions of every format a user can hand in.
critiq_test(malformed_input_test)
# Preemption: stop requests (SIGTERM, SIGINT) and --resume to the same numbers, both learners.
critiq_test(stop_signal_test)

# cmake --install: the installed tree runs with the source tree hidden (needs root, else skipped).
add_test(NAME install_test COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/install_test.sh ${CMAKE_BINARY_DIR} ${CMAKE_SOURCE_DIR})
set_tests_properties(install_test PROPERTIES TIMEOUT 120 SKIP_RETURN_CODE 77)
