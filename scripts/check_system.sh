#!/usr/bin/env bash
# Checks (and, as root with apt-get, installs) the Debian packages that headless MuJoCo
# rendering needs: EGL with Mesa's software driver (llvmpipe).
set -u
need=(libegl1 libegl-mesa0 libgl1-mesa-dri)
missing=()
for p in "${need[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -eq 0 ]; then
  exit 0
fi
echo "spa-lite: headless rendering needs the Debian packages: ${missing[*]}"
if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
  echo "spa-lite: installing them with apt-get ..."
  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}") || {
    echo "spa-lite: ERROR: apt-get could not install ${missing[*]}; install them by hand (sudo apt-get install ${missing[*]})." >&2
    exit 1
  }
else
  echo "spa-lite: ERROR: not root or no apt-get; run: sudo apt-get install ${missing[*]}" >&2
  exit 1
fi
