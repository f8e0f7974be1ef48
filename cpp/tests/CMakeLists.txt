# ctest: unit, contract and learning tests.
include(GoogleTest)
# A test's time limit; sanitizers (scripts/sanitize.sh) run the same code 3-5 times slower.
if(CRITIQ_SANITIZE)
  set(CRITIQ_TEST_TIMEOUT 1200)
else()
  set(CRITIQ_TEST_TIMEOUT 300)
endif()

# Each build's tests keep their temporary folders (fixed names under the temporary directory) in
# its own TMPDIR, so that two builds' suites running at once (sanitize.sh beside a Release ctest)
# cannot read each other's files.
set(CRITIQ_TEST_TMP ${CMAKE_BINARY_DIR}/test-tmp)
file(MAKE_DIRECTORY ${CRITIQ_TEST_TMP})
set(CRITIQ_TEST_ENV "TMPDIR=${CRITIQ_TEST_TMP}")

# critiq_test(FOLDER NAME): FOLDER/NAME.cc, the tests of one module (the folders mirror cpp/).
function(critiq_test folder name)
  add_executable(${name} ${folder}/${name}.cc)
  target_include_directories(${name} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
  target_link_libraries(${name} PRIVATE critiq_learners GTest::gtest_main)
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 30
                       PROPERTIES TIMEOUT ${CRITIQ_TEST_TIMEOUT} ENVIRONMENT ${CRITIQ_TEST_ENV} ${ARGN})
endfunction()

critiq_test(sim env_test)
critiq_test(sim teacher_test)

# MLP, losses and optimisers; the benchmark binary once with a tiny budget, as a smoke test.
critiq_test(nn mlp_test)
critiq_test(nn gru_test)
critiq_test(nn alignment_test)
add_test(NAME bench_mlp_smoke COMMAND bench_mlp --seconds 0.05)
set_tests_properties(bench_mlp_smoke PROPERTIES TIMEOUT 60)
critiq_test(apps cli_test)
# Settings tables, the binary file formats, the discriminator and the critical-state test.
critiq_test(core settings_test)
critiq_test(io binary_io_test)
critiq_test(io npy_test)
critiq_test(io critiq_dataset_test)
critiq_test(imitation discriminator_test)
# One test file per library source: the run folder, metrics table, worker pool, rollouts, lanes,
# and evaluate's job (policies by name, the searcher ceiling, traces).
critiq_test(run run_io_test)
critiq_test(run metrics_test)
critiq_test(run run_folder_test)
critiq_test(core worker_pool_test)
critiq_test(eval rollout_test)
critiq_test(lanes collector_test)
critiq_test(eval evaluate_job_test)
# Learned teachers: policy.bin's view, the network as a Teacher, the refusals.
critiq_test(policy learned_teacher_test)
# The environment server (its Python client: python/tests/test_envs.py).
critiq_test(serve env_server_test)
target_link_libraries(env_server_test PRIVATE critiq_serve)
target_link_libraries(evaluate_job_test PRIVATE critiq_evaluate)
# A checkpoint on a full file system (a small tmpfs: needs root, else skipped).
critiq_test(apps full_disk_test)
foreach(name cli_test full_disk_test)
  target_compile_definitions(${name} PRIVATE CRITIQ_BUILD_DIR="${CMAKE_BINARY_DIR}")
  add_dependencies(${name} evaluate critiq_train bench_sim retry_train)
endforeach()

# Pendulum, the replay buffer and SAC, ReTRy's banks and loop, BC / DAgger / CritiQ, students by
# memory (flags, gru, none: policy.bin, the recurrent state, training on sequences); the learning
# checks (suites named *Slow) are labelled slow, which the sanitizers skip.
critiq_test(sim pendulum_test)
critiq_test(lanes state_bank_test)
critiq_test(rl round_book_test)
foreach(test sac/sac_test sac/recurrent_sac_test rl/retry_test imitation/imitation_test policy/student_test)
  get_filename_component(name ${test} NAME)
  add_executable(${name} ${test}.cc)
  target_include_directories(${name} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
  target_link_libraries(${name} PRIVATE critiq_learners GTest::gtest_main)
  gtest_discover_tests(${name} TEST_FILTER "-*Slow*:*Experiment*" DISCOVERY_TIMEOUT 30
                       PROPERTIES TIMEOUT ${CRITIQ_TEST_TIMEOUT} ENVIRONMENT ${CRITIQ_TEST_ENV})
  gtest_discover_tests(${name} TEST_FILTER "*Slow*" DISCOVERY_TIMEOUT 30
                       PROPERTIES TIMEOUT 1200 LABELS slow ENVIRONMENT ${CRITIQ_TEST_ENV})
  gtest_discover_tests(${name} TEST_FILTER "*Experiment*" DISCOVERY_TIMEOUT 30
                       PROPERTIES TIMEOUT 1200 LABELS experiment ENVIRONMENT ${CRITIQ_TEST_ENV})
endforeach()
add_test(NAME bench_sac_smoke COMMAND bench_sac --steps 300 --seconds 0.05)
set_tests_properties(bench_sac_smoke PROPERTIES TIMEOUT 60)

# Offscreen rendering (OSMesa must work: no skip without it), PNG files, robustness perturbations.
critiq_test(sim renderer_test)
target_link_libraries(renderer_test PRIVATE critiq_render)
critiq_test(sim perturbation_test)
# Hostile files: a table of corruptions of every format a user can hand in.
critiq_test(apps malformed_input_test)
# Preemption: stop requests (SIGTERM, SIGINT) and --resume to the same numbers, both learners.
critiq_test(run stop_signal_test)

# cmake --install: the installed tree runs with the source tree hidden (needs root, else skipped).
add_test(NAME install_test COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/apps/install_test.sh ${CMAKE_BINARY_DIR} ${CMAKE_SOURCE_DIR})
# (Its own mktemp folder, outside the source tree it hides: not the build's TMPDIR.)
set_tests_properties(install_test PROPERTIES TIMEOUT 120 SKIP_RETURN_CODE 77)
