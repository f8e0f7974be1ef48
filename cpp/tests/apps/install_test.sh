#!/usr/bin/env bash
# cmake --install into a fresh prefix, then the installed evaluate with the whole source tree
# hidden (a tmpfs mounted over it in a private mount namespace): it must find its models beside
# itself. Needs root for the namespace; exits 77 (ctest: skipped) without it.
set -euo pipefail
build=$1 src=$2
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
cmake --install "$build" --prefix "$tmp/P" >/dev/null
for f in bin/evaluate bin/critiq_train bin/retry_train share/critiq_retry/models/stretch.xml \
         share/critiq_retry/build_flags.txt share/doc/critiq_retry/LICENSE share/doc/critiq_retry/CITATION.cff; do
  [ -e "$tmp/P/$f" ] || { echo "install_test: $f not installed" >&2; exit 1; }
done
if [ "$(id -u)" -ne 0 ] || ! unshare -m true 2>/dev/null; then
  echo "install_test: needs root for a private mount namespace; skipped" >&2
  exit 77
fi
unshare -m bash -c "mount -t tmpfs tmpfs '$src' && env -u CRITIQ_MODELS_DIR '$tmp/P/bin/evaluate' --task drawer \
  --policy teacher --episodes 5 --seed 1 --quiet --out '$tmp/D'"
grep -q '"success_rate": 1.0' "$tmp/D/final.json" || { cat "$tmp/D/final.json" >&2; exit 1; }
# And the error a missing models folder gives names it.
if out=$(unshare -m bash -c "mount -t tmpfs tmpfs '$src' && mount -t tmpfs tmpfs '$tmp/P/share' && \
    env -u CRITIQ_MODELS_DIR '$tmp/P/bin/evaluate' --task drawer --episodes 1" 2>&1); then
  echo "install_test: evaluate ran without models" >&2; exit 1
fi
echo "$out" | grep -q "cannot read model file" || { echo "install_test: $out" >&2; exit 1; }
echo "install_test: the installed tree runs without the source tree"
