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
target_sources(critiq_sim PRIVATE perturbation.cc)

# Offscreen rendering (OSMesa), PNG frames and MP4s: a library of its own, so that only the
# binaries and tests that render link OSMesa and libpng.
find_package(PkgConfig REQUIRED)
pkg_check_modules(OSMESA REQUIRED IMPORTED_TARGET osmesa)
find_package(PNG REQUIRED)
add_library(critiq_render STATIC renderer.cc png_io.cc recorder.cc)
target_include_directories(critiq_render PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(critiq_render PUBLIC critiq_sim PRIVATE PkgConfig::OSMESA PNG::PNG)
