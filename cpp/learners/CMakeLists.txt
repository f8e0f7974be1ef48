# Learners: policies, evaluation, run folders, settings and file formats, the MLP, BC, DAgger,
# CritiQ, SAC and ReTRy.
add_library(critiq_learners STATIC
  binary_io.cc
  npy.cc
  live_file.cc
  run_io.cc
  stop_signal.cc
  rollout.cc
  evaluation.cc
  mlp.cc
  dense_kernels.cc
  optim.cc
  student.cc
  discriminator.cc
  imitation_config.cc
  imitation.cc
  replay_buffer.cc
  sac.cc
  collector.cc
  retry_config.cc
  retry_checkpoint.cc
  retry.cc
)
target_include_directories(critiq_learners PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(critiq_learners PUBLIC critiq_sim nlohmann_json::nlohmann_json Threads::Threads)
# AVX-512 builds of SAC's sampling call glibc's 16-float exp, tanh and log1p (libmvec, sac.cc).
find_library(CRITIQ_LIBMVEC mvec)
if(CRITIQ_LIBMVEC)
  target_link_libraries(critiq_learners PUBLIC ${CRITIQ_LIBMVEC})
endif()
# build/evaluate's job (policies by name, traces, frames): its own library, so that only what
# renders links OSMesa.
add_library(critiq_evaluate STATIC evaluate_job.cc)
target_link_libraries(critiq_evaluate PUBLIC critiq_learners critiq_render)
