#!/usr/bin/env bash
# The sanitizer build: clang with AddressSanitizer and UndefinedBehaviorSanitizer into
# build-asan/, then ctest's fast suite (no slow or experiment labels) under them. Any report
# (leak, overflow, use after free, undefined behaviour) fails its test. Extra arguments go to ctest;
# `scripts/sanitize.sh --build-only TARGET...` builds only those targets (fuzz.sh's), no tests.
#
# A whole clean run (no extra arguments) on a committed tree writes scripts/sanitize.stamp: the
# hash of what it tested (cpp/, models/, CMakeLists.txt and this script's files at HEAD). CI
# (`scripts/sanitize.sh --check-stamp`) fails when that hash is not the one of the tree it tests,
# so no C++ change lands without a clean sanitizer run: the suite takes about 16 minutes on 2
# cores, too long to run in CI itself. Commit the stamp after the run.
set -euo pipefail
cd "$(dirname "$0")/.."
STAMP=scripts/sanitize.stamp
STAMPED_PATHS=(cpp models CMakeLists.txt scripts/sanitize.sh scripts/lsan.supp)
tested_hash() {
  local p
  for p in "${STAMPED_PATHS[@]}"; do git rev-parse "HEAD:$p"; done | sha1sum | cut -d' ' -f1
}
if [ "${1:-}" = "--check-stamp" ]; then
  want=$(tested_hash)
  have=$(sed -n 's/^tested //p' "$STAMP" 2>/dev/null || true)
  if [ "$have" != "$want" ]; then
    echo "error: ${STAMPED_PATHS[*]} changed since the last clean sanitizer run ($STAMP says ${have:-nothing}, the tree is $want): run scripts/sanitize.sh and commit $STAMP" >&2
    exit 1
  fi
  echo "sanitize: $STAMP matches the tree ($(sed -n 's/^date //p' "$STAMP"))"
  exit 0
fi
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
clean_tree=0
if [ $# -eq 0 ] && git diff --quiet HEAD -- "${STAMPED_PATHS[@]}" 2>/dev/null; then clean_tree=1; fi
# What is tested, taken now: a commit made while the suite runs must not be stamped as tested.
tested=$(tested_hash)
tested_commit=$(git rev-parse HEAD)
(cd build-asan && ctest --output-on-failure -j "$(nproc)" -LE "slow|experiment" "$@" | tee ctest.log)
echo "sanitize: the fast suite is clean under ASan + UBSan"
if [ "$clean_tree" = 1 ]; then
  {
    echo "# scripts/sanitize.sh's last whole clean run (see that script): what it tested, when, where"
    echo "tested $tested"
    echo "commit $tested_commit"
    echo "date $(date -u +%Y-%m-%dT%H:%MZ)"
    echo "compiler $(clang++ --version | head -1)"
    echo "result $(grep -E 'tests passed' build-asan/ctest.log | tail -1)"
  } > "$STAMP"
  echo "sanitize: wrote $STAMP (commit it)"
else
  echo "sanitize: no stamp written (extra arguments, or uncommitted changes in ${STAMPED_PATHS[*]})"
fi
