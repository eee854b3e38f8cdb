#!/usr/bin/env bash
# Installs the Debian packages Deixis needs (liblapack3 for `robotic`, chromium for the
# browser tests, wrk for the load benchmarks) when they are missing. As root with apt-get
# it installs them; otherwise it says which are missing and how to install them.
set -euo pipefail
need=()
[ -e /usr/lib/x86_64-linux-gnu/liblapack.so.3 ] || [ -e /usr/lib/aarch64-linux-gnu/liblapack.so.3 ] \
  || ldconfig -p 2>/dev/null | grep -q 'liblapack.so.3' || need+=(liblapack3)
command -v chromium >/dev/null 2>&1 || need+=(chromium)
command -v wrk >/dev/null 2>&1 || need+=(wrk)
((${#need[@]})) || exit 0
if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
  echo "Installing system packages: ${need[*]}"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq >/dev/null || true
  apt-get install -y -qq --no-install-recommends "${need[@]}" >/dev/null
else
  echo "Missing system packages: ${need[*]}. Install them with: sudo apt-get install ${need[*]}" >&2
  case " ${need[*]} " in *" liblapack3 "*) exit 1 ;; esac
fi
