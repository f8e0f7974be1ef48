# The binaries: thin mains over the libraries' functions.
add_executable(evaluate evaluate.cc)
target_link_libraries(evaluate PRIVATE critiq_learners CLI11::CLI11)
add_executable(bench_sim bench_sim.cc)
target_link_libraries(bench_sim PRIVATE critiq_learners CLI11::CLI11)
add_executable(bench_mlp bench_mlp.cc)
target_link_libraries(bench_mlp PRIVATE critiq_learners CLI11::CLI11)
add_executable(critiq_train critiq_train.cc)
target_link_libraries(critiq_train PRIVATE critiq_learners CLI11::CLI11)
