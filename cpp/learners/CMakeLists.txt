# Learners, in folders by layer. Each folder is a library that links only the layers below it,
# and its files include only from those folders (checked at build time: check_layers.cmake):
#   core       settings tables, enum names, the worker pool, stop signals
#   io         framed binary files, atomic writes, JSON files, .npy, live.bin, snapshots
#   nn         the Eigen MLP and GRU, the dense kernels, losses and optimisers
#   policy     the policy interface, the student network and policy.bin
#   eval       the episode loop, evaluation, evaluate's jobs
#   run        run folders, run options, metrics tables
#   imitation  BC, DAgger and CritiQ (with the discriminator)
#   sac        SAC's agent and replay buffer (n-step returns)
#   lanes      the student's environments stepping side by side, and the state banks
#   rl         SAC and ReTRy runs: their settings, the head start, updates, rows, checkpoints
#   serve      the environment server: a task's environments for a client in another process
# A new learner is a folder beside imitation/ and rl/, linking what it uses below it.

# critiq_layer(NAME FOLDER SOURCES... [DEPS layers...] [LINK targets...]): library critiq_NAME
# from FOLDER's SOURCES, linking the DEPS layers' libraries; FOLDER's files may include from
# FOLDER and from every layer below (the DEPS and what they allow).
function(critiq_layer name folder)
  cmake_parse_arguments(L "" "" "SOURCES;DEPS;LINK" ${ARGN})
  set(allowed ${folder})
  set(libs "")
  foreach(d ${L_DEPS})
    list(APPEND allowed ${CRITIQ_LAYER_${d}_ALLOWED})
    list(APPEND libs critiq_${d})
  endforeach()
  list(REMOVE_DUPLICATES allowed)
  set(CRITIQ_LAYER_${name}_ALLOWED ${allowed} PARENT_SCOPE)
  if(L_SOURCES)
    add_library(critiq_${name} STATIC ${L_SOURCES})
    set(scope PUBLIC)
  else()
    add_library(critiq_${name} INTERFACE)
    set(scope INTERFACE)
  endif()
  target_include_directories(critiq_${name} ${scope} ${CMAKE_CURRENT_SOURCE_DIR})
  target_link_libraries(critiq_${name} ${scope} ${libs} ${L_LINK})
  # The include check runs whenever a file of the folder changes.
  file(GLOB files CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${folder}/*.h ${CMAKE_CURRENT_SOURCE_DIR}/${folder}/*.cc)
  set(stamp ${CMAKE_CURRENT_BINARY_DIR}/layers_${name}.stamp)
  add_custom_command(OUTPUT ${stamp}
    COMMAND ${CMAKE_COMMAND} -DLAYER=${folder} "-DALLOWED=${allowed}" "-DFILES=${files}" -DSTAMP=${stamp}
            -P ${CMAKE_CURRENT_SOURCE_DIR}/check_layers.cmake
    DEPENDS ${files} ${CMAKE_CURRENT_SOURCE_DIR}/check_layers.cmake VERBATIM)
  add_custom_target(critiq_${name}_layers DEPENDS ${stamp})
  add_dependencies(critiq_${name} critiq_${name}_layers)
endfunction()

critiq_layer(core core SOURCES core/stop_signal.cc
             LINK critiq_sim nlohmann_json::nlohmann_json Threads::Threads)
critiq_layer(io io SOURCES io/binary_io.cc io/files.cc io/npy.cc io/live_file.cc io/critiq_dataset.cc DEPS core)
critiq_layer(nn nn SOURCES nn/mlp.cc nn/gru.cc nn/activations.cc nn/dense_kernels.cc nn/optim.cc DEPS io core)
critiq_layer(policy policy SOURCES policy/student.cc policy/learned_teacher.cc DEPS nn io core)
critiq_layer(eval eval SOURCES eval/rollout.cc eval/evaluation.cc DEPS policy nn io core)
# build/evaluate's job (policies by name, traces, frames): its own library, so that only what
# renders links OSMesa.
critiq_layer(evaluate eval SOURCES eval/evaluate_job.cc DEPS eval policy nn io core LINK critiq_render)
critiq_layer(run run SOURCES run/run_io.cc DEPS eval policy nn io core)
critiq_layer(imitation imitation SOURCES imitation/imitation_config.cc imitation/discriminator.cc
             imitation/student_trainer.cc imitation/best_iterate.cc imitation/dataset.cc
             imitation/imitation_checkpoint.cc
             imitation/imitation.cc
             DEPS run eval policy nn io core)
critiq_layer(sac sac SOURCES sac/replay_buffer.cc sac/sequence_replay.cc sac/sac.cc DEPS nn io core)
critiq_layer(lanes lanes SOURCES lanes/collector.cc DEPS sac policy nn io core)
critiq_layer(rl rl SOURCES rl/retry_config.cc rl/retry_checkpoint.cc rl/head_start.cc
             rl/round_book.cc rl/updater.cc rl/retry.cc
             DEPS lanes sac run eval policy nn io core)
critiq_layer(serve serve SOURCES serve/env_server.cc DEPS eval policy nn io core)
# AVX-512 builds of SAC's sampling call glibc's 16-float exp, tanh and log1p (libmvec, sac.cc).
find_library(CRITIQ_LIBMVEC mvec)
if(CRITIQ_LIBMVEC)
  target_link_libraries(critiq_sac PUBLIC ${CRITIQ_LIBMVEC})
endif()

# Every learner layer, for the binaries and tests that use several.
add_library(critiq_learners INTERFACE)
target_link_libraries(critiq_learners INTERFACE critiq_imitation critiq_rl)
