# Learners: policies, evaluation, run folders (and the MLP, BC, DAgger, CritiQ, SAC, ReTRy).
add_library(critiq_learners STATIC
  evaluation.cc
  run_io.cc
  mlp.cc
  optim.cc
  student.cc
  imitation.cc
)
target_include_directories(critiq_learners PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(critiq_learners PUBLIC critiq_sim nlohmann_json::nlohmann_json Threads::Threads)
target_sources(critiq_learners PRIVATE replay_buffer.cc sac.cc retry.cc)
