#!/usr/bin/env bash
# Debian packages the pipeline needs outside Python: EGL + Mesa for offscreen rendering (pyrender on
# PYOPENGL_PLATFORM=egl, llvmpipe on CPU), Chromium for the review page's browser test, and PostgreSQL
# (a throwaway server the review database's tests start on 127.0.0.1; the review server uses it by URL).
# As root, installs what is missing; otherwise prints the exact command and carries on.
set -u
pkgs=(libegl1 libegl-mesa0 libgl1-mesa-dri libgles2 chromium postgresql)
missing=()
for p in "${pkgs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
[ ${#missing[@]} -eq 0 ] && exit 0
if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
  echo "installing Debian packages: ${missing[*]}"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq >/dev/null && apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null \
    || { echo "apt-get install failed; rendering tests will be skipped" >&2; exit 0; }
else
  echo "missing Debian packages; run: sudo apt-get install -y ${missing[*]}" >&2
fi
exit 0
