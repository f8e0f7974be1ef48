#!/usr/bin/env bash
# The sanitizer build: clang with AddressSanitizer and UndefinedBehaviorSanitizer into
# build-asan/, then ctest's fast suite (no slow or experiment labels) under them. Any report
# (leak, overflow, use after free, undefined behaviour) fails its test. Extra arguments go to ctest;
# `scripts/sanitize.sh --build-only TARGET...` builds only those targets (fuzz.sh's), no tests.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
if ! command -v clang++ >/dev/null || ! ls /usr/lib/llvm-*/lib/clang/*/lib/linux/libclang_rt.asan-x86_64.a >/dev/null 2>&1; then
  echo "sanitize: installing clang and libclang-rt-14-dev"
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq clang libclang-rt-14-dev >/dev/null
fi
if [ ! -f build-asan/build.ninja ]; then
  CC=clang CXX=clang++ cmake -S . -B build-asan -G Ninja -DCMAKE_BUILD_TYPE=Release \
    -DCRITIQ_SANITIZE=address,undefined -DCRITIQ_FUZZ=ON >/dev/null
fi
if [ "${1:-}" = "--build-only" ]; then
  shift
  cmake --build build-asan -j "$(nproc)" --target "$@"
  exit 0
fi
cmake --build build-asan -j "$(nproc)"
export ASAN_OPTIONS=detect_leaks=1:abort_on_error=1:strict_string_checks=1
export UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1
export LSAN_OPTIONS=suppressions=$PWD/scripts/lsan.supp:print_suppressions=0
(cd build-asan && ctest --output-on-failure -j "$(nproc)" -LE "slow|experiment" "$@")
echo "sanitize: the fast suite is clean under ASan + UBSan"
