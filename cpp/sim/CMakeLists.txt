# Simulation: MuJoCo plumbing, the Stretch, the three search tasks and their teachers.
add_library(critiq_sim STATIC
  mujoco_util.cc
  env.cc
  stretch.cc
  drawer_search.cc
  push_block_search.cc
  navigation_search.cc
  coin_search.cc
  pendulum.cc
  tasks.cc
)
target_include_directories(critiq_sim PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(critiq_sim PUBLIC mujoco::mujoco Eigen3::Eigen)
