# Teacher-student policy distillation engine: MuJoCo Stretch tasks, teachers, learners.
cmake_minimum_required(VERSION 3.18)
project(critiq_retry LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "" FORCE)
endif()
# The widest SIMD this CPU has, for the MLP's matrix products (AVX2 + FMA roughly doubles them
# against SSE): x86-64-v4 (AVX-512 F/BW/CD/DQ/VL), else v3 (AVX2 + FMA), else v2 (SSE4.2).
# -DCRITIQ_MARCH=x86-64-v3 (or native, ...) overrides it; the build's flags go in build_flags.txt.
file(READ /proc/cpuinfo CPUINFO)
if(CPUINFO MATCHES " avx512f " AND CPUINFO MATCHES " avx512bw " AND CPUINFO MATCHES " avx512cd "
   AND CPUINFO MATCHES " avx512dq " AND CPUINFO MATCHES " avx512vl ")
  set(CRITIQ_MARCH x86-64-v4 CACHE STRING "target ISA")
elseif(CPUINFO MATCHES " avx2 " AND CPUINFO MATCHES " fma ")
  set(CRITIQ_MARCH x86-64-v3 CACHE STRING "target ISA")
else()
  set(CRITIQ_MARCH x86-64-v2 CACHE STRING "target ISA")
endif()
set(CMAKE_CXX_FLAGS_RELEASE "-O2 -DNDEBUG -march=${CRITIQ_MARCH}")
# What the experiment reports name as the build (python/analysis/experiment.py).
file(WRITE ${CMAKE_BINARY_DIR}/build_flags.txt
     "${CMAKE_CXX_COMPILER_ID} ${CMAKE_CXX_COMPILER_VERSION}, ${CMAKE_BUILD_TYPE}: ${CMAKE_CXX_FLAGS_RELEASE}\n")
# Binaries land in build/ directly (build/evaluate, build/critiq_train, ...).
set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})

find_package(mujoco 2.2 REQUIRED)
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(Threads REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(CLI11 REQUIRED)
find_package(GTest REQUIRED)

add_compile_options(-Wall -Wextra -Wno-unused-parameter)
if(CRITIQ_MARCH STREQUAL "x86-64-v4")
  # GCC 12 flags its own avx512fintrin.h (`__m512 __Y = __Y;`) wherever Eigen inlines it; the
  # AVX2 and SSE builds (CI's) keep both warnings for our code.
  add_compile_options(-Wno-uninitialized -Wno-maybe-uninitialized)
endif()
# Sanitizer build (scripts/sanitize.sh): e.g. -DCRITIQ_SANITIZE=address,undefined with clang.
# Every target, tests included, is instrumented; any report aborts the process.
set(CRITIQ_SANITIZE "" CACHE STRING "sanitizers, e.g. address,undefined (empty: none)")
if(CRITIQ_SANITIZE)
  add_compile_options(-fsanitize=${CRITIQ_SANITIZE} -fno-sanitize-recover=all -fno-omit-frame-pointer -g)
  add_link_options(-fsanitize=${CRITIQ_SANITIZE})
endif()
# libFuzzer targets for every loader of a file a user can hand in (cpp/fuzz/, scripts/fuzz.sh);
# needs clang. All code is compiled with libFuzzer's coverage instrumentation, so that it steers
# by the loaders' branches (not only by the target files'); the targets link the fuzzer itself.
option(CRITIQ_FUZZ "build the libFuzzer targets" OFF)
if(CRITIQ_FUZZ)
  add_compile_options(-fsanitize=fuzzer-no-link)
endif()
# Eigen's GEMM takes its packing scratch from the stack up to this size, else from malloc (the
# default limit is 128 KB). At 256-wide layers and batch 256 each block is 256 KB: from malloc,
# glibc handed them back to the kernel every step and page faults took about a tenth of a training
# step (perf, bench_mlp --net 32,256,256,8). Same arithmetic, so the same numbers; threads have
# 8 MB stacks (std::thread's default), and a GEMM holds at most two such blocks.
add_compile_definitions(EIGEN_STACK_ALLOCATION_LIMIT=524288)
# Where the binaries find models/ unless --models or CRITIQ_MODELS_DIR says otherwise: an
# installed binary PREFIX/bin/x looks in PREFIX/<CRITIQ_INSTALLED_MODELS_DIR>, a built one in the
# source tree.
include(GNUInstallDirs)
set(CRITIQ_INSTALLED_MODELS_DIR ${CMAKE_INSTALL_DATADIR}/critiq_retry/models)
add_compile_definitions(CRITIQ_MODELS_DIR="${CMAKE_SOURCE_DIR}/models"
                        CRITIQ_INSTALLED_MODELS_DIR="${CRITIQ_INSTALLED_MODELS_DIR}")

add_subdirectory(cpp/sim)
add_subdirectory(cpp/learners)
add_subdirectory(cpp/apps)

# cmake --install build --prefix P: the binaries in P/bin, the models beside them in
# P/share/critiq_retry/models, the build's flags, the licence and citation. The libraries are
# static, so the tree needs only the system's shared libraries (MuJoCo, OSMesa, libpng).
install(TARGETS evaluate critiq_train retry_train env_server bench_sim bench_mlp bench_sac RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(DIRECTORY models/ DESTINATION ${CRITIQ_INSTALLED_MODELS_DIR} FILES_MATCHING PATTERN "*.xml")
install(FILES ${CMAKE_BINARY_DIR}/build_flags.txt DESTINATION ${CMAKE_INSTALL_DATADIR}/critiq_retry)
install(FILES LICENSE CITATION.cff README.md DESTINATION ${CMAKE_INSTALL_DOCDIR})

enable_testing()
add_subdirectory(cpp/tests)
if(CRITIQ_FUZZ)
  add_subdirectory(cpp/fuzz)
endif()
